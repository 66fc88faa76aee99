//! libFuzzer entry of the `graph` target: `src/targets/graph.rs` (docs/fuzzing.md).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| dart_fuzz::targets::graph::run(data));
