//! libFuzzer entry of the `mixer_link` target: `src/targets/mixer_link.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::mixer_link::run(data));
