//! Logs of the built-in missions recorded by an earlier build (`tests/data/golden`, see
//! its README) replay bit for bit with this one: a refactoring that changes no behaviour
//! keeps every publication of every block identical. A change that alters behaviour on
//! purpose re-records them (`tests/data/golden/README.md` says how) and says why in its
//! commit.

mod common;
use common::dart;

fn replays(name: &str) {
    let path = format!(
        "{}/tests/data/golden/{name}.mcap",
        env!("CARGO_MANIFEST_DIR")
    );
    let (code, out, err) = dart(&["replay", &path]);
    assert_eq!(code, 0, "{name}: {out}{err}");
    assert!(out.contains("replay ok"), "{name}: {out}");
}

#[test]
fn gate_mission_replays_bit_for_bit() {
    replays("dart2_gates");
}

#[test]
fn rendered_gate_mission_replays_bit_for_bit() {
    replays("dart2_gates_rendered");
}

#[test]
fn line_missions_of_every_chapter_4_variant_replay_bit_for_bit() {
    for g in [
        "dart10_fcf_cf",
        "dart10_fcf_mf",
        "dart11_scf_mf_2dof",
        "dart12_scf_mf_3dof",
    ] {
        replays(g);
    }
}

/// Each golden log replayed with the graph that the built-in file of its mission
/// merges to today (instead of the graph stored in the log): the graph files as
/// written now (shared values, includes) still make every recorded publication.
#[test]
fn built_in_graphs_as_written_now_reproduce_the_golden_logs() {
    let reg = dart::registry().unwrap();
    for name in [
        "dart2_gates",
        "dart2_gates_rendered",
        "dart10_fcf_cf",
        "dart10_fcf_mf",
        "dart11_scf_mf_2dof",
        "dart12_scf_mf_3dof",
    ] {
        let path = format!(
            "{}/tests/data/golden/{name}.mcap",
            env!("CARGO_MANIFEST_DIR")
        );
        let mut log = dart::load::read_log(&path).unwrap();
        let now = dart::load::load_graph(name, &[]).unwrap();
        // the same blocks with the same values, whatever the layout of the text: every
        // gate of the world, not only those this log's 8 s reach
        let then = dart_framework::graph::load_checked(
            &dart_framework::graph::MemSource {
                files: vec![("log.ron".into(), log.graph_text.clone())],
            },
            "log.ron",
            &reg,
            &[],
        )
        .unwrap();
        assert_eq!(then.blocks.len(), now.blocks.len(), "{name}");
        for (a, b) in then.blocks.iter().zip(&now.blocks) {
            assert_eq!((&a.name, &a.kind, a.rate_hz), (&b.name, &b.kind, b.rate_hz));
            for p in a.spec.params {
                let v = |g: &dart_framework::graph::GraphBlock| {
                    g.params.parse::<ron::Value>(p.name).unwrap()
                };
                assert_eq!(v(a), v(b), "{name}: {}.{}", a.name, p.name);
            }
        }
        log.graph_text = now.text;
        let r = dart_framework::record::replay_on(&log, &reg, &[], &[], &dart::platform()).unwrap();
        assert!(
            !matches!(r.end, dart_framework::exec::RunEnd::Fault(_)),
            "{name}: {:?}",
            r.end
        );
        assert!(r.divergence.is_none(), "{name}: {}", r.divergence.unwrap());
        assert!(r.compared > 1000, "{name}: {} compared", r.compared);
    }
}
