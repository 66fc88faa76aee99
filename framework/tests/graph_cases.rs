//! The graph checker's cases as data, like rtic's ui tests: every
//! `graph_cases/NAME.ron` is loaded from disk and checked against the test registry
//! (`tests/common`), and what the checker says must equal `graph_cases/NAME.out`
//! byte for byte: every `FILE:LINE:COL: error: ...` line of a graph with mistakes, or
//! for a valid graph its blocks (kind, rate, deadline, process) and the wires between
//! processes. Files that cases include (and that are not cases) live in
//! `graph_cases/include/`.
//!
//! Adding a case is adding `NAME.ron` and `NAME.out`. `DART_BLESS=1 cargo test -p
//! dart-framework --test graph_cases` writes the `.out` of every case whose output
//! changed: read the diff before committing it.

mod common;

use dart_framework::graph::{self, FsSource};
use std::path::{Path, PathBuf};

/// What the checker says about `case`, with the case directory left out of paths.
fn check(case: &Path, dir: &Path) -> String {
    let src = FsSource { builtin: None };
    let name = case.display().to_string();
    let said = match graph::load_checked(&src, &name, &common::registry(), &[]) {
        Err(errors) => errors.iter().map(|e| format!("{e}\n")).collect(),
        Ok(g) => {
            let mut s = format!(
                "ok: {} blocks, {} wires, base tick {} Hz\n",
                g.blocks.len(),
                g.wires.len(),
                g.time.base_hz
            );
            for (i, b) in g.blocks.iter().enumerate() {
                s.push_str(&format!(
                    "block {}: {}, {} Hz, deadline {} ticks, process {}\n",
                    b.name,
                    b.kind,
                    b.rate_hz,
                    b.deadline_ticks,
                    g.process(i)
                ));
            }
            for w in g.cross_process_wires() {
                s.push_str(&format!(
                    "cross-process wire {} -> {}.{}\n",
                    g.output_name(w.from, w.from_port),
                    g.blocks[w.to].name,
                    g.blocks[w.to].spec.inputs[w.to_port].name
                ));
            }
            s
        }
    };
    said.replace(&format!("{}/", dir.display()), "")
}

fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    v.sort();
    v
}

#[test]
fn every_case_says_what_its_out_file_says() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/graph_cases");
    let cases = files(&dir, "ron");
    assert!(cases.len() >= 40, "{} cases", cases.len());
    let bless = std::env::var_os("DART_BLESS").is_some();
    let mut failures = Vec::new();
    for case in &cases {
        let got = check(case, &dir);
        let out = case.with_extension("out");
        let want = std::fs::read_to_string(&out).ok();
        if want.as_deref() == Some(got.as_str()) {
            continue;
        }
        if bless {
            std::fs::write(&out, &got).unwrap();
            eprintln!("blessed {}", out.display());
            continue;
        }
        failures.push(match want {
            None => format!("{}: no .out file; the checker says:\n{got}", case.display()),
            Some(want) => format!(
                "{}:\n--- expected\n{want}--- the checker says\n{got}",
                case.display()
            ),
        });
    }
    for out in files(&dir, "out") {
        if !out.with_extension("ron").exists() {
            failures.push(format!("{}: no .ron file for it", out.display()));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}
