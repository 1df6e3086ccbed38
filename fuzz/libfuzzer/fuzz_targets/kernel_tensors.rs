#![no_main]
//! `texavatars_fuzz_harness::targets::kernel_tensors` under libFuzzer.
libfuzzer_sys::fuzz_target!(|data: &[u8]| texavatars_fuzz_harness::targets::kernel_tensors(data));
