//! The fuzz targets of `dart` (docs/fuzzing.md): [`targets`] holds one plain function
//! per target, [`support`] what they share. The libFuzzer binaries in `fuzz_targets/`
//! only wrap them.

pub mod support;
pub mod targets;
