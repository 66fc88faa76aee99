//! Every DART variant flies its scenario in the built-in simulator (issue: simulator),
//! with the thesis's result tables as bounds, and a recorded mission replays bit-exactly.

mod common;

use common::{json_f64 as f, sim_json};
use serde_json::Value;
use std::process::Command;

fn sim(args: &[&str]) -> Value {
    sim_json(args).1
}

#[test]
fn gate_mission_at_0_8_tracks_better_than_the_real_flights() {
    let dir = std::env::temp_dir().join(format!("dart-gates-report-{}", std::process::id()));
    // the default: DART-2, three gates, 0.8 m/s
    let s = sim(&["--report", dir.to_str().unwrap()]);
    assert_eq!(s["completed"], true, "{s}");
    assert_eq!(s["gates_crossed"], serde_json::json!([0, 1, 2]));
    // the report's crossings, found geometrically on the true path (through each
    // gate's opening), are the planner's, in its order, during the flight
    let text = std::fs::read_to_string(dir.join("crossings.csv")).unwrap();
    let rows: Vec<(f64, u32)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let (t, g) = l.split_once(',').unwrap();
            (t.parse().unwrap(), g.parse().unwrap())
        })
        .collect();
    assert_eq!(
        rows.iter().map(|r| r.1).collect::<Vec<_>>(),
        [0, 1, 2],
        "{text}"
    );
    assert!(
        rows.windows(2).all(|w| w[0].0 < w[1].0)
            && rows[0].0 > 0.0
            && rows[2].0 < f(&s, &["sim_seconds"]),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    // thesis 5.8, real flights at 0.8 m/s: x 4.144, y 1.944, z 4.319 cm, yaw 2.217 deg
    assert!(f(&s, &["sigma_truth_cm", "x"]) < 4.144, "{s}");
    assert!(f(&s, &["sigma_truth_cm", "y"]) < 1.944, "{s}");
    assert!(f(&s, &["sigma_truth_cm", "z"]) < 4.319, "{s}");
    assert!(f(&s, &["sigma_truth_yaw_deg"]) < 2.217, "{s}");
    assert!(f(&s, &["sigma_estimate_cm", "z"]) < 4.319, "{s}");
    // the T265 model: sub-centimetre
    assert!(f(&s, &["estimator_rms_error_cm"]) < 1.0, "{s}");
    assert!(
        f(&s, &["sim_seconds"]) > 20.0 && f(&s, &["sim_seconds"]) < 90.0,
        "{s}"
    );
}

#[test]
fn gate_mission_at_0_1_tracks_better_than_the_real_flights() {
    let s = sim(&["--speed", "0.1", "--seed", "2"]);
    assert_eq!(s["completed"], true, "{s}");
    assert_eq!(s["gates_crossed"], serde_json::json!([0, 1, 2]));
    // thesis 5.8, real flights at 0.1 m/s: x 2.996, y 1.253, z 4.364 cm, yaw 0.6427 deg
    assert!(f(&s, &["sigma_truth_cm", "x"]) < 2.996, "{s}");
    assert!(f(&s, &["sigma_truth_cm", "y"]) < 1.253, "{s}");
    assert!(f(&s, &["sigma_truth_cm", "z"]) < 4.364, "{s}");
    assert!(f(&s, &["sigma_truth_yaw_deg"]) < 0.6427, "{s}");
}

/// Flies the line; `thesis_y` is the thesis's real hover figure along y (estimate
/// against the set-point, 4.22; SIMULATION.md).
fn line(graph: &str, thesis_y: f64) -> Value {
    let s = sim(&[graph, "--scenario", "line"]);
    assert_eq!(s["completed"], true, "{graph}: {s}");
    // a straight line of 2.5 m at 0.1 m/s peak, tracked within centimetres ...
    for axis in ["x", "y", "z"] {
        // ... except the altitude of FCF-CF: its fixed camera and vision-only attitude
        // turn the tag's attitude errors (1.3 deg std and 38 % small flips for a 20 px
        // tag seen face-on) into altitude errors 4 m away, which its estimate does not
        // see (estimator RMS error about 10 cm); the thesis flew it at 5.35 cm
        let bound = if axis == "y" && graph == "dart10_fcf_cf" {
            8.0
        } else {
            5.0
        };
        assert!(
            f(&s, &["sigma_truth_cm", axis]) < bound,
            "{graph} {axis}: {s}"
        );
    }
    // the thesis's own figure, estimate against set-point, is met
    assert!(
        f(&s, &["sigma_estimate_cm", "y"]) < thesis_y,
        "{graph}: {s}"
    );
    s
}

#[test]
fn chapter_4_variants_fly_the_line_with_the_thesis_ordering() {
    // thesis 4.6.2, hover at 4 m, sigma along y: FCF-CF 5.35, FCF-MF 4.01, SCF-2DOF
    // 1.77 cm (SCF-3DOF: not given along y; its x 2.54 cm)
    let cf = line("dart10_fcf_cf", 5.35);
    let mf = line("dart10_fcf_mf", 4.01);
    let s2 = line("dart11_scf_mf_2dof", 1.77);
    let s3 = line("dart12_scf_mf_3dof", 1.77);
    let y = |s: &Value| f(s, &["sigma_truth_cm", "y"]);
    let x = |s: &Value| f(s, &["sigma_truth_cm", "x"]);
    // table of 4.6.2: SCF-MF-2DOF beats FCF-MF and FCF-CF along y (altitude) ...
    assert!(
        y(&s2) < y(&mf) && y(&s2) < y(&cf),
        "y: cf {} mf {} 2dof {}",
        y(&cf),
        y(&mf),
        y(&s2)
    );
    // ... and SCF-MF-3DOF beats SCF-MF-2DOF along x (yaw no longer enters)
    assert!(x(&s3) < x(&s2), "x: 2dof {} 3dof {}", x(&s2), x(&s3));
    // the estimate-based figure of (4.22) shows the same ordering along y
    let ye = |s: &Value| f(s, &["sigma_estimate_cm", "y"]);
    assert!(ye(&s2) < ye(&mf) && ye(&s2) < ye(&cf));
}

/// `--scenario hover` (4.6.2): the line graph held at its start point, 4 m in front of
/// the marker, for --settle + 70 s; complete when held to the end on target.
#[test]
fn the_hover_scenario_holds_the_start_point_for_70_seconds() {
    let s = sim(&["dart11_scf_mf_2dof", "--scenario", "hover"]);
    assert_eq!(s["completed"], true, "{s}");
    // 5 s of settling and 70 s of statistics (Fig. 4.13's interval), not the 600 s cap
    assert!((f(&s, &["sim_seconds"]) - 75.0).abs() < 1e-9, "{s}");
    // the estimator publishes at 200 Hz: 70 s of samples from 5 s on
    let n = f(&s, &["samples"]);
    assert!((n - 70.0 * 200.0).abs() <= 2.0, "{n}");
    // still air: the hover of the ideal simulator is held within a few centimetres
    for axis in ["x", "y", "z"] {
        let v = f(&s, &["sigma_truth_cm", axis]);
        assert!(v > 0.0 && v < 5.0, "{axis}: {s}");
    }
    // a shorter hover is --duration; the hover has no speed and no gates
    let short = sim(&[
        "dart11_scf_mf_2dof",
        "--scenario",
        "hover",
        "--duration",
        "20",
    ]);
    assert_eq!(short["completed"], true, "{short}");
    assert!((f(&short, &["sim_seconds"]) - 20.0).abs() < 1e-9);
    for (args, says) in [
        (&["--scenario", "hover", "--speed", "0.1"][..], "no speed"),
        (
            &["dart2_gates", "--scenario", "hover"][..],
            "no `trajectory` block",
        ),
        (
            &[
                "--scenario",
                "hover",
                "--param",
                "trajectory.start_time=3.0",
            ][..],
            "never starts the line",
        ),
    ] {
        let (code, out, err) = common::dart(&[&["sim"][..], args].concat());
        assert_ne!(code, 0, "{args:?}: {out}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn same_seed_same_mission_other_seed_other_noise() {
    let a = sim(&["--seed", "5"]);
    let b = sim(&["--seed", "5"]);
    let c = sim(&["--seed", "6"]);
    let key = |s: &Value| {
        (
            s["sigma_truth_cm"].to_string(),
            s["sim_seconds"].to_string(),
        )
    };
    assert_eq!(key(&a), key(&b));
    assert_ne!(key(&a), key(&c));
}

#[test]
fn a_recorded_simulated_mission_replays_bit_exactly() {
    let dir = std::env::temp_dir().join(format!("dart-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("gates.mcap");
    let log = log.to_str().unwrap();
    let s = sim(&["--record", log, "--duration", "12"]);
    assert!(f(&s, &["sim_seconds"]) >= 12.0 - 1e-9, "{s}");
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(["replay", log])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.starts_with("replay ok"), "{text}");
    // changing the controller changes exactly what it feeds: the first divergence is
    // a control command
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(["replay", log, "--param", "control.kp_x=0.5"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("block control port command"), "{text}");
}

#[test]
fn report_writes_csv_and_plots() {
    let dir = std::env::temp_dir().join(format!("dart-report-{}", std::process::id()));
    let s = sim(&["--report", dir.to_str().unwrap(), "--duration", "8"]);
    assert!(s["sim_seconds"].as_f64().is_some());
    for f in [
        "samples.csv",
        "trajectory_3d.png",
        "axes.png",
        "summary.json",
    ] {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 300, "{f}: {len} bytes");
    }
    let png = std::fs::read(dir.join("axes.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}
