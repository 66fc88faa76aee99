//! libFuzzer entry of the `specs` target: `src/targets/specs.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::specs::run(data));
