//! libFuzzer entry of the `camera_file` target: `src/targets/camera_file.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::camera_file::run(data));
