//! libFuzzer entry of the `mcap` target: `src/targets/mcap.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::mcap::run(data));
