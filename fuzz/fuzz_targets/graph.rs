//! Graph loader (framework/src/graph): `load` with includes between in-memory files,
//! `--param` overrides, `check` against the binary's real registry
//! (`dart::registry()`), then what `dart run` does with a checked graph: build every
//! block (`Runtime::new`).
//!
//! Input: a bundle of files (`dart_fuzz::split_bundle`): the text up to the first
//! `//@file NAME` line is `main.ron`, each such line starts another file; lines
//! `//@param BLOCK.NAME=VALUE` add overrides. Seeds: the built-in graphs of
//! graphs/files/ with their includes.
//! Properties: no panic; a graph that `check` accepts builds (graph check accepts
//! what run accepts), and its self-contained text (`Graph::text`, stored in logs)
//! loads and checks again to the same blocks and base rate (what replay relies on).
#![no_main]

use dart_framework::Registry;
use dart_framework::exec::Runtime;
use dart_framework::graph::{self, MemSource, Override};
use dart_fuzz::{MAIN, split_bundle};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn registry() -> &'static Registry {
    static R: OnceLock<Registry> = OnceLock::new();
    R.get_or_init(dart::registry)
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let bundle = split_bundle(text);
    let overrides: Vec<Override> = bundle
        .params
        .iter()
        .filter_map(|p| p.parse().ok())
        .collect();
    let src = MemSource {
        files: bundle.files,
    };
    let Ok(mut merged) = graph::load(&src, MAIN) else {
        return;
    };
    if merged.apply(&overrides).is_err() {
        return;
    }
    let Ok(g) = merged.check(registry()) else {
        return;
    };
    let again = MemSource {
        files: vec![("<log>/graph.ron".into(), g.text.clone())],
    };
    match graph::load_checked(&again, "<log>/graph.ron", registry(), &[]) {
        Ok(h) => {
            assert_eq!(h.time.base_hz, g.time.base_hz);
            assert_eq!(h.blocks.len(), g.blocks.len());
            assert_eq!(h.wires.len(), g.wires.len());
        }
        Err(es) => panic!("the checked graph's own text does not check again: {es:?}"),
    }
    if std::env::var_os("DART_FUZZ_NO_BUILD").is_none() {
        if let Err(e) = Runtime::new(g, 0) {
            panic!("graph check accepted a graph that run rejects: {e}");
        }
    }
});
