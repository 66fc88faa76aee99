//! libFuzzer entry of the `mavlink` target: `src/targets/mavlink.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::mavlink::run(data));
