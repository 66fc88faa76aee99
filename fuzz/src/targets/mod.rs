//! The fuzz targets, each a plain function `run(data: &[u8])` that feeds one input to
//! the code under test and asserts its properties (docs/fuzzing.md lists them). A
//! panic is a finding.
//!
//! Each is wrapped twice: by `fuzz_targets/NAME.rs`, a one-line `fuzz_target!` for
//! libFuzzer (`fuzz/fuzz.sh run NAME`), and by the main workspace's
//! `tests/fuzz_corpus.rs`, which includes this module by path and runs every committed
//! input of `fuzz/corpus/NAME/` through [`ALL`] on every `cargo test`.

pub mod block_csv;
pub mod camera_file;
pub mod graph;
pub mod hil;
pub mod mavlink;
pub mod mcap;
pub mod mixer_link;
pub mod ppm;
pub mod sbus;
pub mod specs;

/// A target: feeds one input to the code under test, panics on a finding.
pub type Target = fn(&[u8]);

/// Every target by name: the name of its binary (`fuzz_targets/NAME.rs`), of its
/// corpus (`fuzz/corpus/NAME/`) and of its dictionary (`fuzz/dict/NAME.dict`).
pub const ALL: &[(&str, Target)] = &[
    ("graph", graph::run),
    ("mcap", mcap::run),
    ("block_csv", block_csv::run),
    ("camera_file", camera_file::run),
    ("sbus", sbus::run),
    ("ppm", ppm::run),
    ("mixer_link", mixer_link::run),
    ("mavlink", mavlink::run),
    ("hil", hil::run),
    ("specs", specs::run),
];
