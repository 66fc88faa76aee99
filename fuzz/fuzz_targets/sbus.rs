//! libFuzzer entry of the `sbus` target: `src/targets/sbus.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::sbus::run(data));
