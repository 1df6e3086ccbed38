#![no_main]
//! `texavatars_fuzz_harness::targets::flame_model_parts` under libFuzzer.
libfuzzer_sys::fuzz_target!(|data: &[u8]| texavatars_fuzz_harness::targets::flame_model_parts(data));
