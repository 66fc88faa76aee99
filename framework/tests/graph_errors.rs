//! Every graph error names file:line:col (issue: framework core, item 2).

mod common;
use common::*;

fn one(text: &str) -> String {
    error_of(&[("g.ron", text)])
}

/// The first error of a graph that reports follow-on errors too.
fn first(text: &str) -> String {
    load(&[("g.ron", text)])
        .err()
        .expect("graph unexpectedly valid")[0]
        .to_string()
}

fn assert_at(err: &str, at: &str, contains: &str) {
    assert!(
        err.starts_with(&format!("{at}: error: ")),
        "wrong place: {err}"
    );
    assert!(err.contains(contains), "wrong message: {err}");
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
}

#[test]
fn ron_syntax_error() {
    let e = one("(\n    blocks: {\n        \"src\": (kind: \"counter\" rate: 200),\n    },\n)");
    assert_at(&e, "g.ron:3:33", "syntax");
}

#[test]
fn unknown_top_level_field() {
    let e = one("(\n  blox: {},\n)");
    assert_at(&e, "g.ron:2:3", "unknown field `blox`");
}

#[test]
fn unknown_kind_with_suggestion() {
    let e = one("(\n  blocks: {\n    \"a\": (kind: \"countr\"),\n  },\n)");
    assert_at(
        &e,
        "g.ron:3:18",
        "unknown block kind `countr` (did you mean `counter`?)",
    );
}

#[test]
fn unknown_output_port() {
    let e = first(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n  wires: [\"a.out -> b.x\"],\n)",
    );
    assert_at(
        &e,
        "g.ron:6:14",
        "has no output port `out` (its outputs: y)",
    );
}

#[test]
fn unknown_input_port() {
    let e = one(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n  wires: [\"a.y -> b.x\", \"a.y ->  b.nope\"],\n)",
    );
    assert_at(&e, "g.ron:6:36", "has no input port `nope`");
}

#[test]
fn unknown_block_in_wire() {
    let e = one(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n  },\n  wires: [\"a.y -> zz.x\"],\n)",
    );
    assert_at(&e, "g.ron:5:19", "no block named `zz`");
}

#[test]
fn unknown_parameter() {
    let e = one("(\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1, kk: 2)),\n  },\n)");
    // also reports the unconnected input; check the first error's place
    let errs = load(&[("g.ron", "(\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1, kk: 2)),\n    \"a\": (kind: \"counter\"),\n  },\n  wires: [\"a.y -> b.x\"],\n)")]).err().unwrap();
    assert_eq!(errs.len(), 1);
    assert_at(
        &errs[0].to_string(),
        "g.ron:3:40",
        "unknown parameter `kk` for `gain` (did you mean `k`?)",
    );
    drop(e);
}

fn with_src(block_line: &str) -> String {
    format!(
        "(\n  blocks: {{\n    \"a\": (kind: \"counter\"),\n{block_line}\n  }},\n  wires: [\"a.y -> b.x\"],\n)"
    )
}

#[test]
fn missing_parameter() {
    let e = one(&with_src("    \"b\": (kind: \"gain\"),"));
    assert_at(&e, "g.ron:4:6", "missing parameter `k`");
}

#[test]
fn wrong_parameter_type_names_the_parameter() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", params: (k: \"big\")),",
    ));
    assert_at(
        &e,
        "g.ron:4:37",
        "parameter `k`: expected a number, found `\"big\"`",
    );
}

#[test]
fn parameter_out_of_range() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", params: (k: 1000.0)),",
    ));
    assert_at(
        &e,
        "g.ron:4:37",
        "parameter `k`: value 1000 is outside [-100, 100]",
    );
}

#[test]
fn parameter_not_among_choices() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", params: (k: 1, mode: \"thrice\")),",
    ));
    assert_at(&e, "g.ron:4:46", "\"thrice\" is not one of plain, twice");
}

#[test]
fn rate_not_allowed() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", rate: 100, params: (k: 1)),",
    ));
    assert_at(
        &e,
        "g.ron:4:31",
        "rate 100 Hz is not allowed for `gain` (allowed: 20|22|30|44|200 Hz)",
    );
}

#[test]
fn deadline_zero_rejected() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", deadline: 0.0, params: (k: 1)),",
    ));
    assert_at(&e, "g.ron:4:35", "0 is not allowed");
}

#[test]
fn deadline_longer_than_period_rejected() {
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", rate: 200, deadline: 0.01, params: (k: 1)),",
    ));
    assert_at(&e, "g.ron:4:46", "at most the period");
}

#[test]
fn type_mismatch_on_wire() {
    let e = first(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"s\": (kind: \"att_sink\"),\n  },\n  wires: [\"a.y -> s.q\"],\n)",
    );
    assert_at(
        &e,
        "g.ron:6:19",
        "type mismatch: `a.y` publishes Scalar but `s.q` expects Attitude",
    );
}

#[test]
fn unconnected_required_input() {
    let e = one("(\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n)");
    assert_at(
        &e,
        "g.ron:3:6",
        "required input `b.x` (Scalar) is not connected",
    );
}

#[test]
fn duplicate_block_name() {
    let e = one(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"a\": (kind: \"counter\"),\n  },\n)",
    );
    assert_at(
        &e,
        "g.ron:4:6",
        "duplicate block name `a` (first declared at g.ron:3:6)",
    );
}

#[test]
fn input_fed_twice() {
    let e = one(
        "(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n    \"c\": (kind: \"counter\"),\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n  wires: [\n    \"a.y -> b.x\",\n    \"c.y -> b.x\",\n  ],\n)",
    );
    assert_at(&e, "g.ron:9:13", "input `b.x` is fed twice");
}

#[test]
fn malformed_wire() {
    let e =
        one("(\n  blocks: {\n    \"a\": (kind: \"counter\"),\n  },\n  wires: [\"a.y => b.x\"],\n)");
    assert_at(&e, "g.ron:5:12", "must look like");
}

#[test]
fn include_not_found_points_at_the_include() {
    let e = error_of(&[("g.ron", "(\n  include: [\"nope.ron\"],\n)")]);
    assert_at(&e, "g.ron:2:14", "no graph named `nope.ron`");
}

#[test]
fn errors_in_included_files_name_that_file() {
    let base = "(\n  blocks: {\n    \"a\": (kind: \"counter\", rate: 0),\n  },\n)";
    let e = error_of(&[
        ("top.ron", "(\n  include: [\"base.ron\"],\n)"),
        ("base.ron", base),
    ]);
    assert_at(&e, "base.ron:3:34", "rate 0 Hz is not allowed");
}

#[test]
fn include_cycle_rejected() {
    let e = error_of(&[
        ("a.ron", "(include: [\"b.ron\"])"),
        ("b.ron", "(include: [\"a.ron\"])"),
    ]);
    assert!(e.contains("include cycle"), "{e}");
}

#[test]
fn several_errors_are_all_reported() {
    let errs = load(&[(
        "g.ron",
        "(\n  blocks: {\n    \"a\": (kind: \"nope\"),\n    \"b\": (kind: \"gain\", params: (k: 500)),\n  },\n)",
    )])
    .err()
    .unwrap();
    assert_eq!(errs.len(), 2, "{errs:#?}");
}

#[test]
fn includes_override_and_remove() {
    let base = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0, mode: "twice")),
        "extra": (kind: "counter", rate: 20),
        "p": (kind: "probe", rate: 20),
    },
    wires: ["src.y -> amp.x", "extra.y -> p.x"],
)"#;
    let top = r#"(
    include: ["base.ron"],
    blocks: {
        "amp": (rate: 44, params: (k: 3.0)),
        "src2": (kind: "counter", rate: 200),
    },
    remove: ["extra", "p"],
    wires: ["src2.y -> amp.x"],
)"#;
    let g = load(&[("top.ron", top), ("base.ron", base)]).unwrap();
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
    let g2 = load(&[("top.ron", top2), ("base.ron", base)]).unwrap();
    assert!(g2.blocks[1].params.text("k").is_err());
}

#[test]
fn merged_text_reloads_to_the_same_graph() {
    let base = "(\n  blocks: {\n    \"a\": (kind: \"counter\", rate: 200, params: (noise: 0.5)),\n    \"b\": (kind: \"gain\", rate: 30, deadline: 0.01, params: (k: -1.5)),\n  },\n  wires: [\"a.y -> b.x\"],\n)";
    let g = load(&[("g.ron", base)]).unwrap();
    let g2 = load(&[("m.ron", &g.text)]).unwrap();
    assert_eq!(g2.text, g.text);
    assert_eq!(g2.blocks[1].deadline_ticks, g.blocks[1].deadline_ticks);
    assert_eq!(g.blocks[1].deadline_ticks, 6); // 0.01 s at 600 Hz
}

#[test]
fn partial_base_files_allow_unconnected_inputs_but_includers_do_not() {
    let base =
        "(\n  partial: true,\n  blocks: {\n    \"b\": (kind: \"gain\", params: (k: 1)),\n  },\n)";
    assert!(load(&[("base.ron", base)]).is_ok());
    let top = "(\n  include: [\"base.ron\"],\n)";
    let e = error_of(&[("top.ron", top), ("base.ron", base)]);
    assert_at(
        &e,
        "base.ron:4:6",
        "required input `b.x` (Scalar) is not connected",
    );
}

#[test]
fn wcet_must_be_positive_seconds() {
    // `    "b": (kind: "gain", wcet: -1e-3, ...`: the value starts at column 31
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", wcet: -1e-3, params: (k: 1)),",
    ));
    assert_at(
        &e,
        "g.ron:4:31",
        "`wcet` must be a positive number of seconds",
    );
    let e = one(&with_src(
        "    \"b\": (kind: \"gain\", wcet: \"fast\", params: (k: 1)),",
    ));
    assert_at(&e, "g.ron:4:31", "`wcet`");
}

#[test]
fn wcet_is_kept_and_survives_the_merged_text() {
    let text = with_src("    \"b\": (kind: \"gain\", wcet: 0.0005, params: (k: 1)),");
    let g = load(&[("g.ron", &text)]).unwrap();
    let b = g.block("b").unwrap();
    assert_eq!(g.blocks[b].wcet_s, Some(0.0005));
    assert_eq!(g.blocks[g.block("a").unwrap()].wcet_s, None);
    let g2 = load(&[("m.ron", &g.text)]).unwrap();
    assert_eq!(g2.blocks[g2.block("b").unwrap()].wcet_s, Some(0.0005));
}
