//! Graph loader (framework/src/graph): `load` with includes between in-memory files,
//! `--param` overrides, `check` against the binary's real registry
//! (`dart::registry()`; `check` builds every block, as `dart graph check` does), then
//! what `dart run` does with the same files: `load_runnable` (here `graph::runnable`
//! on the same check's result, which is how `load_runnable` is written) and
//! `Runtime::new`.
//!
//! Input: a bundle of files (`support::split_bundle`): the text up to the first
//! `//@file NAME` line is `main.ron`, each such line starts another file; lines
//! `//@param BLOCK.NAME=VALUE` add overrides. Seeds: the built-in graphs of
//! graphs/files/ with their includes.
//!
//! Properties: no panic (in loading, checking or any block's build); a refused graph
//! gets at least one error, none of them empty; `graph check` accepts exactly what
//! `run` accepts: a checked complete graph passes `load_runnable` and builds
//! (`Runtime::new`), a checked partial one is refused by `load_runnable` with an error
//! and a graph `check` refuses `load_runnable` refuses too; a checked graph's
//! self-contained text (`Graph::text`, what `dart graph expand` prints and logs store)
//! loads and checks again to the same blocks, wires, base rate and `partial`, and
//! expands to itself.

use crate::support::{MAIN, registry, split_bundle};
use dart_framework::exec::Runtime;
use dart_framework::graph::{self, GraphError, MemSource, Override};

pub fn run(data: &[u8]) {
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
    let mut merged = graph::load(&src, MAIN);
    merged.apply(&overrides);
    // `load_runnable` is `load`, `apply`, `check` and `runnable`: checking once and
    // passing the result through `runnable` is what `dart run` gets, without building
    // every block a second time
    let checked = merged.check(registry());
    let runnable = graph::runnable(&merged, MAIN, checked.clone());
    let g = match checked {
        Ok(g) => g,
        Err(es) => {
            clear(&es);
            match runnable {
                Ok(_) => panic!("run accepts a graph that check refuses: {es:?}"),
                Err(rs) => clear(&rs),
            }
            return;
        }
    };
    match (&runnable, merged.partial) {
        (Ok(_), false) => {}
        (Err(rs), true) => clear(rs),
        (Ok(_), true) => panic!("run accepts a partial graph"),
        (Err(rs), false) => panic!("graph check accepted a graph that run refuses: {rs:?}"),
    }

    // the expanded text, as a log stores it and replay reads it
    let name = "<log>/graph.ron";
    let again = MemSource {
        files: vec![(name.into(), g.text.clone())],
    };
    let reloaded = graph::load(&again, name);
    assert_eq!(reloaded.partial, merged.partial, "{}", g.text);
    let h = match reloaded.check(registry()) {
        Ok(h) => h,
        Err(es) => panic!("the checked graph's own text does not check again: {es:?}"),
    };
    assert_eq!(h.time, g.time);
    assert_eq!(h.wires, g.wires);
    assert_eq!(h.blocks.len(), g.blocks.len());
    for (a, b) in h.blocks.iter().zip(&g.blocks) {
        assert_eq!(
            (&a.name, &a.kind, a.rate_hz, a.deadline_ticks, &a.process),
            (&b.name, &b.kind, b.rate_hz, b.deadline_ticks, &b.process)
        );
        assert!(a.params.iter().eq(b.params.iter()), "{}: params", a.name);
    }
    assert_eq!(
        h.text, g.text,
        "the expanded text does not expand to itself"
    );

    if !merged.partial {
        // what `dart run` builds (the blocks were built once by `check` already)
        if let Err(e) = Runtime::new(g, 0) {
            panic!("graph check accepted a graph that run cannot build: {e}");
        }
    }
}

/// A refusal says something: at least one error, each with a message.
fn clear(es: &[GraphError]) {
    assert!(!es.is_empty(), "refused without an error");
    for e in es {
        assert!(!e.message.trim().is_empty(), "an empty error: {e:?}");
    }
}
