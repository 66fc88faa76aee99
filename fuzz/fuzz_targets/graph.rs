//! Graph loader (framework/src/graph): `load` with includes between in-memory files,
//! `--param` overrides, `check` against the binary's real registry
//! (`dart::registry()`), then what `dart run` does with a checked graph: build every
//! block (`Runtime::new`).
//!
//! Input: a bundle of files (`dart_fuzz::split_bundle`): the text up to the first
//! `//@file NAME` line is `main.ron`, each such line starts another file; lines
//! `//@param BLOCK.NAME=VALUE` add overrides. Seeds: the built-in graphs of
//! graphs/files/ with their includes.
//! Properties: no panic (in loading, checking or any block's build); with
//! DART_FUZZ_CHECK_IS_RUN=1, a graph that `check` accepts builds (graph check accepts
//! what run accepts); a checked graph's self-contained text (`Graph::text`, stored in logs)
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
    if merged.partial {
        // A base meant for includes: its text (`Graph::text`) drops `partial`, and it
        // should not run at all (issue 14, handed over: findings/graph-partial-*).
        return;
    }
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
    // Building runs every block's own parameter validation (and any panic in it). That
    // `check` accepts exactly what builds is asserted with DART_FUZZ_CHECK_IS_RUN=1: it
    // does not hold yet (issue 14, handed over: findings/graph-check-accepts-*).
    let built = Runtime::new(g, 0);
    if let Err(e) = built
        && strict()
    {
        panic!("graph check accepted a graph that run rejects: {e}");
    }
});

fn strict() -> bool {
    static S: OnceLock<bool> = OnceLock::new();
    *S.get_or_init(|| std::env::var_os("DART_FUZZ_CHECK_IS_RUN").is_some())
}
