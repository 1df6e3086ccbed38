#![no_main]
//! `texavatars_fuzz_harness::targets::checkpoint` under libFuzzer.
libfuzzer_sys::fuzz_target!(|data: &[u8]| texavatars_fuzz_harness::targets::checkpoint(data));
