//! libFuzzer entry of the `block_csv` target: `src/targets/block_csv.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::block_csv::run(data));
