//! libFuzzer entry of the `hil` target: `src/targets/hil.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::hil::run(data));
