//! libFuzzer entry of the `ppm` target: `src/targets/ppm.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::ppm::run(data));
