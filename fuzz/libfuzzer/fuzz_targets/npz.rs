#![no_main]
//! `texavatars_fuzz_harness::targets::npz` under libFuzzer.
libfuzzer_sys::fuzz_target!(|data: &[u8]| texavatars_fuzz_harness::targets::npz(data));
