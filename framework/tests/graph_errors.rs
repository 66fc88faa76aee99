//! The graph loader and checker beyond single error messages (those are data:
//! `graph_cases/*.ron` with their `.out`, run by `graph_cases.rs`): merge results,
//! the merged text (`dart graph expand`) checking and running identically, overrides
//! from the command line, the bounds on files, blocks and bytes, placement, and
//! "check accepts exactly what run accepts".

mod common;
use common::*;
use dart_framework::exec::{Observer, Runtime};
use dart_framework::graph::{self, Override, limits};
use dart_framework::msg::AnySlot;
use dart_framework::{Graph, Tick};

fn assert_at(err: &str, at: &str, contains: &str) {
    assert!(
        err.starts_with(&format!("{at}: error: ")),
        "wrong place: {err}"
    );
    assert!(err.contains(contains), "wrong message: {err}");
}

fn with_overrides(files: &[(&str, &str)], o: &[&str]) -> Result<Graph, Vec<String>> {
    let o: Vec<Override> = o.iter().map(|s| s.parse().unwrap()).collect();
    graph::load_checked(&mem(files), files[0].0, &registry(), &o)
        .map_err(|es| es.iter().map(|e| e.to_string()).collect())
}

/// Every publication of a lockstep run: (tick, channel, CDR bytes).
#[derive(Default)]
struct Trace(Vec<(Tick, usize, Vec<u8>)>);

impl Observer for Trace {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let mut bytes = Vec::new();
        slot.encode(&mut bytes);
        self.0.push((tick, ch, bytes));
    }
}

fn trace(g: Graph, seconds: f64, seed: u64) -> Trace {
    let end = g.time.ticks(seconds).unwrap();
    let mut rt = Runtime::new(g, seed).unwrap();
    let mut t = Trace::default();
    rt.run_until(end, &mut t);
    t
}

#[test]
fn valid_graph_checks() {
    let g = load(&[(
        "g.ron",
        r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0)),
    },
    wires: ["src.y -> amp.x"],
)"#,
    )])
    .unwrap();
    assert_eq!(g.blocks.len(), 2);
    assert_eq!(g.time.base_hz, 600);
    assert_eq!(g.processes(), ["main"]);
    assert_eq!(g.cross_process_wires().count(), 0);
}

const BASE: &str = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0, mode: "twice")),
        "extra": (kind: "counter", rate: 20),
        "p": (kind: "probe", rate: 20),
    },
    wires: ["src.y -> amp.x", "extra.y -> p.x"],
)"#;

#[test]
fn includes_override_and_remove() {
    let top = r#"(
    include: ["base.ron"],
    blocks: {
        "amp": (rate: 44, params: (k: 3.0)),
        "src2": (kind: "counter", rate: 200),
    },
    remove: ["extra", "p"],
    wires: ["src2.y -> amp.x"],
)"#;
    let g = load(&[("top.ron", top), ("base.ron", BASE)]).unwrap();
    let names: Vec<&str> = g.blocks.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["src", "amp", "src2"]);
    let amp = &g.blocks[1];
    assert_eq!(amp.rate_hz, 44);
    assert_eq!(amp.params.f64("k").unwrap(), 3.0);
    assert_eq!(amp.params.string("mode").unwrap(), "twice"); // merged, not replaced
    assert_eq!(
        g.wires.len(),
        1,
        "the derived wire replaced the base wire into amp.x"
    );
    assert_eq!(g.wires[0].from, 2);
    // changing the kind drops the base parameters
    let top2 = "(\n  include: [\"base.ron\"],\n  blocks: { \"amp\": (kind: \"probe\") },\n)";
    let g2 = load(&[("top.ron", top2), ("base.ron", BASE)]).unwrap();
    assert!(g2.blocks[1].params.text("k").is_err());
}

/// The merged text of a graph with includes, overrides, removals, placement and
/// command-line parameters loads to the same graph and runs to the same publications.
#[test]
fn merged_text_checks_and_runs_identically() {
    let nav = r#"(
    partial: true,
    process: "nav",
    blocks: {
        "filt": (kind: "gain", rate: 30, deadline: 0.01, params: (k: 2.0, mode: "twice")),
        "p": (wcet: 0.0005, process: "log"),
    },
    wires: ["filt.y -> p.x"],
)"#;
    let top = r#"(
    include: ["base.ron", "nav.ron"],
    process: "sim",
    blocks: {
        // noise draws from each block's generator: a changed seed or name would show
        "src": (kind: "counter", params: (noise: 0.5 /* a comment inside */)),
        "amp": (params: (k: -1.5)),
        "gen": (kind: "counter", rate: 20),
    },
    remove: ["extra"],
    wires: ["src.y -> filt.x", "gen.y -> amp.fb"],
)"#;
    let files = [("top.ron", top), ("base.ron", BASE), ("nav.ron", nav)];
    let g = with_overrides(&files, &["src.noise=0.25"]).unwrap();
    // base.ron's blocks stay in `main` (its default), `p` moves to `log`, nav.ron's
    // `filt` is in `nav`, this file's new `gen` in `sim`
    assert_eq!(g.processes(), ["main", "log", "nav", "sim"]);
    let g2 = load(&[("merged.ron", &g.text)]).unwrap();
    assert_eq!(g2.text, g.text, "the merged text is a fixed point");
    assert_eq!(g2.blocks.len(), g.blocks.len());
    for (a, b) in g.blocks.iter().zip(&g2.blocks) {
        assert_eq!(
            (
                &a.name,
                &a.kind,
                a.rate_hz,
                a.deadline_ticks,
                &a.process,
                a.wcet_s
            ),
            (
                &b.name,
                &b.kind,
                b.rate_hz,
                b.deadline_ticks,
                &b.process,
                b.wcet_s
            )
        );
        for p in a.spec.params {
            assert_eq!(a.params.text(p.name).ok(), b.params.text(p.name).ok());
        }
    }
    assert_eq!(g.wires, g2.wires);
    let cross: Vec<_> = g.cross_process_wires().copied().collect();
    assert_eq!(cross, g2.cross_process_wires().copied().collect::<Vec<_>>());
    let names: Vec<String> = cross
        .iter()
        .map(|w| {
            format!(
                "{} -> {}",
                g.output_name(w.from, w.from_port),
                g.blocks[w.to].name
            )
        })
        .collect();
    assert_eq!(names, ["filt.y -> p", "src.y -> filt", "gen.y -> amp"]);
    assert_eq!(g.blocks[g.block("filt").unwrap()].deadline_ticks, 6); // 0.01 s at 600 Hz
    assert_eq!(g.blocks[g.block("p").unwrap()].wcet_s, Some(0.0005));
    assert_eq!(
        g.blocks[g.block("src").unwrap()]
            .params
            .f64("noise")
            .unwrap(),
        0.25
    );
    let (t1, t2) = (trace(g, 2.0, 7), trace(g2, 2.0, 7));
    assert!(t1.0.len() > 400, "{} publications", t1.0.len());
    assert!(t1.0 == t2.0, "the merged graph runs differently");
}

#[test]
fn named_values_are_written_out_in_the_merged_text() {
    let base = r#"(
    values: {"k": 2.0, "noise": 0.5},
    blocks: {
        "src": (kind: "counter", params: (noise: "$noise")),
        "amp": (kind: "gain", params: (k: "$k")),
    },
    wires: ["src.y -> amp.x"],
)"#;
    // the top file gives `k` again: every use follows, the base's too
    let top = r#"(
    include: ["base.ron"],
    values: {"k": -3.0, "other": 7.0},
    blocks: {"amp2": (kind: "gain", params: (k: "$k"))},
    wires: ["amp.y -> amp2.x"],
)"#;
    let files = [("top.ron", top), ("base.ron", base)];
    let g = with_overrides(&files, &[]).unwrap();
    let k = |g: &Graph, b: &str| g.blocks[g.block(b).unwrap()].params.f64("k").unwrap();
    assert_eq!((k(&g, "amp"), k(&g, "amp2")), (-3.0, -3.0));
    assert_eq!(g.blocks[0].params.f64("noise").unwrap(), 0.5);
    // the merged text is self-contained: values written out, no references left
    assert!(
        !g.text.contains('$') && !g.text.contains("values"),
        "{}",
        g.text
    );
    let g2 = load(&[("merged.ron", &g.text)]).unwrap();
    assert_eq!(g2.text, g.text);
    assert!(trace(g, 1.0, 3).0 == trace(g2, 1.0, 3).0);
    // a command-line value may refer to a named value as well
    let g3 = with_overrides(&files, &["amp2.k=\"$other\""]).unwrap();
    assert_eq!((k(&g3, "amp"), k(&g3, "amp2")), (-3.0, 7.0));
    let Err(e) = with_overrides(&files, &["amp2.k=\"$nope\""]) else {
        panic!("an unknown value is an error")
    };
    assert_eq!(e.len(), 1);
    assert_at(&e[0], "<command line>:1:1", "no value named `nope`");
}

#[test]
fn a_comment_in_a_command_line_value_does_not_break_the_merged_text() {
    let g = with_overrides(&[("g.ron", BASE)], &["amp.k=4.0 // four", "src.noise=0.5"]).unwrap();
    let g2 = load(&[("m.ron", &g.text)]).unwrap();
    assert_eq!(g2.blocks[1].params.f64("k").unwrap(), 4.0);
    assert_eq!(g2.blocks[0].params.f64("noise").unwrap(), 0.5);
}

#[test]
fn partial_base_merged_text_stays_partial() {
    let base =
        "(\n  partial: true,\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n)";
    let g = load(&[("base.ron", base)]).unwrap();
    assert!(g.text.contains("partial: true"), "{}", g.text);
    assert!(load(&[("m.ron", &g.text)]).is_ok());
}

#[test]
fn a_partial_base_keeps_its_named_values_in_the_merged_text() {
    // a base whose block refers to a value, and a file of values only that it includes
    let values = "(partial: true, values: {\"k\": 2.0, \"unused\": [1, 2]})";
    let base = r#"(
    partial: true,
    include: ["values.ron"],
    blocks: {"amp": (kind: "gain", params: (k: "$k"))},
)"#;
    let g = load(&[("base.ron", base), ("values.ron", values)]).unwrap();
    assert_eq!(g.blocks[0].params.f64("k").unwrap(), 2.0);
    // the merged base still declares the values and still refers to them ...
    assert!(g.text.contains(r#""k": 2.0"#), "{}", g.text);
    assert!(g.text.contains(r#"k: "$k""#), "{}", g.text);
    // ... so that a graph including the merged base can give `k` again
    let top = r#"(
    include: ["merged.ron"],
    values: {"k": -4.0},
    blocks: {"src": (kind: "counter")},
    wires: ["src.y -> amp.x"],
)"#;
    let g2 = load(&[("top.ron", top), ("merged.ron", &g.text)]).unwrap();
    assert_eq!(g2.blocks[0].params.f64("k").unwrap(), -4.0);
    assert!(!g2.text.contains('$'), "{}", g2.text);
    // a file of values alone checks as a base; alone and not partial, it has no blocks
    assert!(load(&[("values.ron", values)]).unwrap().blocks.is_empty());
    let Err(e) = with_overrides(&[("v.ron", "(values: {\"k\": 1.0})")], &[]) else {
        panic!("a graph of values only that is not partial has no blocks")
    };
    assert_eq!(e, ["error: the graph has no blocks"]);
}

#[test]
fn wcet_is_kept_and_survives_the_merged_text() {
    let text = "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"b\": (kind: \"gain\", wcet: 0.0005, params: (k: 1)),\n  },\n  wires: [\"a.y -> b.x\"],\n)";
    let g = load(&[("g.ron", text)]).unwrap();
    let b = g.block("b").unwrap();
    assert_eq!(g.blocks[b].wcet_s, Some(0.0005));
    assert_eq!(g.blocks[g.block("a").unwrap()].wcet_s, None);
    let g2 = load(&[("m.ron", &g.text)]).unwrap();
    assert_eq!(g2.blocks[g2.block("b").unwrap()].wcet_s, Some(0.0005));
}

#[test]
fn command_line_overrides_are_checked_with_the_file() {
    let es = with_overrides(&[("g.ron", BASE)], &["nope.k=1", "amp.k=1000", "amp.kk=1"])
        .err()
        .unwrap();
    assert_eq!(es.len(), 3, "{es:#?}");
    assert_eq!(
        es[0],
        "<command line>:1:1: error: --param: no block named `nope`"
    );
    assert_at(
        &es[1],
        "<command line>:1:1",
        "unknown parameter `kk` for `gain`",
    );
    assert_at(
        &es[2],
        "<command line>:1:1",
        "value 1000 is outside [-100, 100]",
    );
    // a build refusal caused by the command line points at it
    let w = "(\n  blocks: {\n    \"w\": (kind: \"window\"),\n  },\n)";
    let es = with_overrides(&[("w.ron", w)], &["w.hi=-5"]).err().unwrap();
    assert_eq!(
        es,
        [
            "<command line>:1:1: error: block `w` (window): parameter `hi`: must be above lo (0), is -5"
        ]
    );
}

#[test]
fn a_partial_base_checks_but_does_not_run() {
    let base =
        "(\n  partial: true,\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n)";
    let src = mem(&[("base.ron", base)]);
    assert!(graph::load_checked(&src, "base.ron", &registry(), &[]).is_ok());
    let es = graph::load_runnable(&src, "base.ron", &registry(), &[])
        .err()
        .expect("a partial graph must not run");
    assert_eq!(es.len(), 1);
    assert!(
        es[0]
            .to_string()
            .contains("is a partial graph (`partial: true`): a base meant to be included"),
        "{}",
        es[0]
    );
    // the file that includes it is complete, and runs
    let top = "(\n  include: [\"base.ron\"],\n  blocks: { \"a\": (kind: \"counter\") },\n  wires: [\"a.y -> b.x\"],\n)";
    let src = mem(&[("top.ron", top), ("base.ron", base)]);
    assert!(graph::load_runnable(&src, "top.ron", &registry(), &[]).is_ok());
}

#[test]
fn too_many_blocks_is_one_error() {
    let mut text = String::from("(\n  blocks: {\n");
    for i in 0..limits::MAX_BLOCKS + 500 {
        text.push_str(&format!("    \"c{i}\": (kind: \"counter\"),\n"));
    }
    text.push_str("  },\n)\n");
    let es = load(&[("g.ron", &text)]).err().unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    // block number MAX_BLOCKS (0-based) is on line MAX_BLOCKS + 3
    assert_at(
        &es[0].to_string(),
        &format!("g.ron:{}:6", limits::MAX_BLOCKS + 3),
        "more than 1024 blocks",
    );
}

#[test]
fn too_many_wires_is_one_error() {
    let mut text = String::from("(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n");
    let n = limits::MAX_WIRES + 10;
    for i in 0..n {
        text.push_str(&format!("    \"p{i}\": (kind: \"probe\"),\n"));
    }
    text.push_str("  },\n  wires: [\n");
    for i in 0..n {
        text.push_str(&format!("    \"a.y -> p{i}.x\",\n"));
    }
    text.push_str("  ],\n)\n");
    // more blocks than allowed too: two errors, no follow-on (the graph is incomplete)
    let es: Vec<String> = load(&[("g.ron", &text)])
        .err()
        .unwrap()
        .iter()
        .map(|e| e.to_string())
        .collect();
    assert_eq!(es.len(), 2, "{es:#?}");
    assert!(es[0].contains("more than 1024 blocks"), "{}", es[0]);
    assert!(es[1].contains("more than 8192 wires"), "{}", es[1]);
}

#[test]
fn file_and_total_sizes_are_bounded_for_every_source() {
    // in memory too (a log's graph text): one byte over 1 MiB
    let big = format!(
        "(blocks: {{ \"a\": (kind: \"counter\") }})\n{}",
        "/".repeat(limits::MAX_FILE_BYTES as usize)
    );
    let es = load(&[("top.ron", "(include: [\"big.ron\"])"), ("big.ron", &big)])
        .err()
        .unwrap();
    assert_eq!(es.len(), 1);
    assert_at(
        &es[0].to_string(),
        "top.ron:1:13",
        "`big.ron` is larger than 1 MiB",
    );
    // nine files just under 1 MiB each exceed the 8 MiB of one graph
    let pad = |i: usize| {
        format!(
            "(blocks: {{ \"a{i}\": (kind: \"counter\") }})\n//{}\n",
            "x".repeat(limits::MAX_FILE_BYTES as usize - 100)
        )
    };
    let names: Vec<String> = (0..9).map(|i| format!("f{i}.ron")).collect();
    let texts: Vec<String> = (0..9).map(pad).collect();
    let list: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
    let top = format!("(include: [{}])", list.join(", "));
    let mut files = vec![("top.ron", top.as_str())];
    files.extend(
        names
            .iter()
            .map(String::as_str)
            .zip(texts.iter().map(String::as_str)),
    );
    let es = load(&files).err().unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert!(
        es[0]
            .to_string()
            .contains("larger than 8 MiB together (at `f8.ron`)"),
        "{}",
        es[0]
    );
}

#[test]
fn repeated_includes_are_merged_once_and_counted() {
    // eight files, each including the next eight times: 8^7 merges before includes
    // were de-duplicated (it never finished); now each file is merged once, where
    // first included, and the 56 entries are well under the bound
    let names: Vec<String> = (0..8).map(|i| format!("f{i}.ron")).collect();
    let texts: Vec<String> = (0..8)
        .map(|i| match names.get(i + 1) {
            Some(next) => format!(
                "(include: [{}], blocks: {{ \"c{i}\": (kind: \"counter\") }})",
                vec![format!("{next:?}"); 8].join(", ")
            ),
            None => "(blocks: { \"c7\": (kind: \"counter\") })".into(),
        })
        .collect();
    let files: Vec<(&str, &str)> = names
        .iter()
        .map(String::as_str)
        .zip(texts.iter().map(String::as_str))
        .collect();
    let g = load(&files).unwrap();
    let mut blocks: Vec<&str> = g.blocks.iter().map(|b| b.name.as_str()).collect();
    blocks.sort();
    assert_eq!(blocks, ["c0", "c1", "c2", "c3", "c4", "c5", "c6", "c7"]);
    // repeats count against the bound of include entries: 300 of one file
    let top = format!("(include: [{}])", vec!["\"f7.ron\""; 300].join(", "));
    let es = load(&[("top.ron", &top), ("f7.ron", &texts[7])])
        .err()
        .unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert!(
        es[0]
            .to_string()
            .contains("more than 256 includes in one graph (repeats counted)"),
        "{}",
        es[0]
    );
}

#[test]
fn an_empty_file_name_is_named_so() {
    // `dart graph check ""` and `include: [""]` read the directory `.`
    let src = graph::FsSource { builtin: None };
    let es = graph::load_checked(&src, "", &registry(), &[])
        .err()
        .unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert!(
        es[0].to_string().contains("an empty graph file name"),
        "{}",
        es[0]
    );
    let dir = std::env::temp_dir().join(format!("dart-empty-include-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let top = dir.join("top.ron");
    std::fs::write(&top, "(include: [\"\"])").unwrap();
    let es = graph::load_checked(&src, top.to_str().unwrap(), &registry(), &[])
        .err()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_at(
        &es[0].to_string(),
        &format!("{}:1:13", top.display()),
        "an empty graph file name",
    );
}

#[test]
fn too_many_files_is_an_error() {
    // a chain of 70 files, each including the next
    let names: Vec<String> = (0..70).map(|i| format!("f{i}.ron")).collect();
    let texts: Vec<String> = (0..70)
        .map(|i| match names.get(i + 1) {
            Some(next) => format!("(include: [{next:?}])"),
            None => "(blocks: { \"a\": (kind: \"counter\") })".into(),
        })
        .collect();
    let files: Vec<(&str, &str)> = names
        .iter()
        .map(String::as_str)
        .zip(texts.iter().map(String::as_str))
        .collect();
    let es = load(&files).err().unwrap();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert!(
        es[0]
            .to_string()
            .contains("more than 64 files in one graph (`f64.ron` is one too many)"),
        "{}",
        es[0]
    );
}

/// `graph check` accepts exactly what `run` accepts: every case that checks builds and
/// runs, and the cases whose blocks refuse their parameters at build time fail the
/// check (they are in `graph_cases/build_*.ron`).
#[test]
fn every_graph_that_checks_builds_and_runs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/graph_cases");
    let src = graph::FsSource { builtin: None };
    let mut ran = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "ron") {
            continue;
        }
        let name = p.display().to_string();
        match graph::load_runnable(&src, &name, &registry(), &[]) {
            Ok(g) => {
                let end = g.time.ticks(0.2).unwrap();
                let mut rt = Runtime::new(g, 1).unwrap_or_else(|e| panic!("{name}: {e}"));
                rt.run_until(end, &mut ());
                ran += 1;
            }
            Err(es) if name.contains("/build_error") => {
                assert!(
                    es[0].message.contains("(window): parameter"),
                    "{name}: {es:?}"
                );
            }
            Err(_) => {}
        }
    }
    assert!(ran >= 5, "{ran} graphs ran");
}

#[test]
fn a_named_value_used_past_the_merged_graphs_size_is_refused_once() {
    // a 600 kB value used by ten blocks: written out, 6 MB, more than a graph file may
    // be; refused at the use that passes 1 MiB, once, before it is copied ten times
    let big = format!("1.{}", "0".repeat(600_000));
    let blocks: String = (0..10)
        .map(|i| format!("        \"g{i}\": (kind: \"gain\", params: (k: \"$big\")),\n"))
        .collect();
    let text = format!(
        "(\n    partial: true,\n    values: {{ \"big\": {big} }},\n    blocks: {{\n{blocks}    }},\n)\n"
    );
    let es = load(&[("big.ron", &text)]).err().expect("refused");
    assert_eq!(es.len(), 1, "{es:#?}");
    let e = es[0].to_string();
    assert_at(
        &e,
        "big.ron:6:42",
        "parameter `k` of block `g1`: the graph's parameters written out pass the 1 MiB a \
         merged graph may have (value `big` written out here)",
    );
    // within the bound, the value is used as any other
    let one = format!(
        "(\n    partial: true,\n    values: {{ \"big\": {big} }},\n    blocks: {{\n        \"g0\": (kind: \"gain\", params: (k: \"$big\")),\n    }},\n)\n"
    );
    assert!(load(&[("one.ron", &one)]).is_ok());
}
