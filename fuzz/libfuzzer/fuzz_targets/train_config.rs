#![no_main]
//! `texavatars_fuzz_harness::targets::train_config` under libFuzzer.
libfuzzer_sys::fuzz_target!(|data: &[u8]| texavatars_fuzz_harness::targets::train_config(data));
