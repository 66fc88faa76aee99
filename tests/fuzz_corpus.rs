//! Replays the committed fuzz corpora (`fuzz/corpus/TARGET/`) through the fuzz
//! targets' own functions (`fuzz/src/targets/`, compiled here by path), without
//! libFuzzer, so that `cargo test` catches a regression on any input the fuzzing
//! campaign found interesting (docs/fuzzing.md, "Corpus replay").
//!
//! Each target's properties are asserted by its function; a panic is caught per input
//! and reported with the file's name. Every file is replayed, no sampling: the whole
//! corpus (about 4 400 files) takes a few seconds in the dev profile.

#[allow(dead_code)]
#[path = "../fuzz/src/support.rs"]
mod support;
#[allow(dead_code)]
#[path = "../fuzz/src/targets/mod.rs"]
mod targets;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

thread_local! {
    /// Set while a corpus input runs: its panic is caught and listed, not printed.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// One panic hook for the whole process (tests run on parallel threads): it prints
/// as the default one does, except for the inputs' caught panics.
fn quiet_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                default(info);
            }
        }));
    });
}

/// `fuzz/findings/*.bundle`: graph inputs that once broke a property.
fn findings() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/findings");
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "bundle"));
    v.sort();
    v
}

fn replay(target: &str) {
    let run = targets::ALL
        .iter()
        .find(|(name, _)| *name == target)
        .map(|(_, f)| *f)
        .expect("a target of fuzz/src/targets");
    let all = corpus(target);
    assert!(!all.is_empty(), "fuzz/corpus/{target} is empty");
    let mut files = all;
    if target == "graph" {
        // the reproducers of what the campaign found (docs/fuzzing.md, "Findings")
        files.extend(findings());
    }
    quiet_hook();
    let mut failed = Vec::new();
    for f in &files {
        let data = std::fs::read(f).expect("a corpus file");
        QUIET.with(|q| q.set(true));
        let result = catch_unwind(AssertUnwindSafe(|| run(&data)));
        QUIET.with(|q| q.set(false));
        if let Err(p) = result {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            failed.push(format!("{}: {msg}", f.display()));
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} inputs of fuzz/corpus/{target} fail (reproduce with \
         `fuzz/fuzz.sh repro {target} FILE`):\n{}",
        failed.len(),
        files.len(),
        failed.join("\n")
    );
}

#[test]
fn every_target_has_a_corpus_and_a_replay_here() {
    // a target added to fuzz/src/targets without a test below fails here
    let here: Vec<&str> = TESTED.to_vec();
    let all: Vec<&str> = targets::ALL.iter().map(|(n, _)| *n).collect();
    assert_eq!(here, all);
    for t in all {
        assert!(!corpus(t).is_empty(), "fuzz/corpus/{t}");
    }
}

const TESTED: &[&str] = &[
    "graph",
    "mcap",
    "block_csv",
    "camera_file",
    "sbus",
    "ppm",
    "mixer_link",
    "mavlink",
    "hil",
    "specs",
];

#[test]
fn graph() {
    replay("graph");
}

#[test]
fn mcap() {
    replay("mcap");
}

#[test]
fn block_csv() {
    replay("block_csv");
}

#[test]
fn camera_file() {
    replay("camera_file");
}

#[test]
fn sbus() {
    replay("sbus");
}

#[test]
fn ppm() {
    replay("ppm");
}

#[test]
fn mixer_link() {
    replay("mixer_link");
}

#[test]
fn mavlink() {
    replay("mavlink");
}

#[test]
fn hil() {
    replay("hil");
}

#[test]
fn specs() {
    replay("specs");
}
