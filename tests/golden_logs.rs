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
