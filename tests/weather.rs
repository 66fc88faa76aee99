//! `dart sim --realism`: the ideal profile is today's simulator bit for bit, the thesis
//! profile's draws follow the seed, and its figures land within ±30 % of the thesis's
//! real flights (issue 15 part 2; docs/simulator.md "Weather and realism"). The models
//! themselves are tested against their equations in their unit tests (sim/src/dryden.rs,
//! discrete_gust.rs, wind.rs, battery.rs, ground_effect.rs, thrust_spread.rs,
//! rotor_vibration.rs, quadrotor.rs).

mod common;

use common::{dart, json_f64 as f, sim_json, tmp};
use serde_json::Value;

/// Everything of a summary but the wall time.
fn figures(mut v: Value) -> Value {
    v.as_object_mut().unwrap().remove("wall_seconds");
    v
}

fn within(got: f64, thesis: f64, what: &str, s: &Value) {
    assert!(
        (got / thesis - 1.0).abs() <= 0.3,
        "{what}: {got:.3} against the thesis's {thesis} (more than 30 % off)\n{s}"
    );
}

#[test]
fn ideal_is_the_default_and_changes_nothing() {
    let (_, a) = sim_json(&["--duration", "12"]);
    let (_, b) = sim_json(&["--duration", "12", "--realism", "ideal"]);
    assert_eq!(figures(a), figures(b));
    // a recorded ideal flight replays bit for bit (and the golden logs of
    // tests/golden_logs.rs pin the ideal bits against the files of tests/data)
}

#[test]
fn the_thesis_profile_follows_the_seed_and_replays() {
    let log = tmp("weather", "thesis.mcap");
    let log = log.to_str().unwrap();
    let args = |seed: &'static str| vec!["--realism", "thesis", "--duration", "12", "--seed", seed];
    let (_, a) = sim_json(&[args("4").as_slice(), &["--record", log]].concat());
    let (_, b) = sim_json(&args("4"));
    let (_, c) = sim_json(&args("5"));
    let (_, ideal) = sim_json(&["--duration", "12", "--seed", "4"]);
    // same seed, same bits; another seed, another draw (wind, gusts, rotors, battery)
    assert_eq!(figures(a.clone()), figures(b));
    assert_eq!(
        a["realism"], "thesis",
        "the summary names the profile flown"
    );
    assert_eq!(ideal["realism"], "ideal");
    assert_ne!(
        figures(a.clone())["sigma_truth_cm"],
        figures(c)["sigma_truth_cm"]
    );
    assert_ne!(a["sigma_truth_cm"], ideal["sigma_truth_cm"]);
    let (code, out, err) = dart(&["replay", log]);
    assert_eq!(code, 0, "{out}\n{err}");
    let _ = std::fs::remove_file(log);
}

#[test]
fn the_profile_is_a_file_a_user_can_edit() {
    // the built-in profile given as a file is the same flight; a profile that names a
    // parameter the plant does not have is refused with the file's name
    let dir = tmp("weather", "profiles");
    std::fs::create_dir_all(&dir).unwrap();
    let own = dir.join("calm.ron");
    std::fs::write(
        &own,
        "(partial: true, blocks: {\"plant\": (params: (wind_speed: 1.5, wind_direction: 1.0)), \"nope\": (params: (x: 1.0))})",
    )
    .unwrap();
    let (code, out, err) = dart(&["sim", "--realism", own.to_str().unwrap(), "--duration", "2"]);
    assert_ne!(code, 0, "{out}");
    assert!(
        err.contains("calm.ron") && err.contains("--realism"),
        "{err}"
    );
    std::fs::write(
        &own,
        "(partial: true, blocks: {\"plant\": (params: (wind_speed: 1.5, wind_direction: 1.5707963267948966))})",
    )
    .unwrap();
    let (_, windy) = sim_json(&["--realism", own.to_str().unwrap(), "--duration", "12"]);
    let (_, calm) = sim_json(&["--duration", "12"]);
    // a steady 1.5 m/s wind across the path (+x) pushes the drone off along x
    assert!(
        f(&windy, &["sigma_truth_cm", "x"]) > f(&calm, &["sigma_truth_cm", "x"]),
        "{windy}\n{calm}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The p50 over `n` seeds (1..=n) of `dart sim ARGS --monte-carlo n --json`: every
/// mission completes; the spreads of `--json` (docs/monte_carlo.md).
fn study(args: &[&str], n: u32) -> Value {
    let n = n.to_string();
    let (code, s) = sim_json(&[args, &["--monte-carlo", &n, "--jobs", "2"]].concat());
    assert_eq!(code, 0, "{args:?}: every mission completes\n{s}");
    assert_eq!(s["completed"].as_u64(), Some(n.parse().unwrap()), "{s}");
    s
}

/// Thesis 5.8, the gate mission at 0.8 m/s (estimate − set-point, which is what the
/// thesis's table reports): x 4.144, y 1.944, z 4.319 cm, yaw 2.217°. Single seeds
/// scatter (a draught from any direction, gusts or none): the median over 24 seeds,
/// the statistic of `--monte-carlo`, is what lands within ±30 % on every axis.
#[test]
fn thesis_profile_gate_mission_is_within_30_percent_of_the_real_flights() {
    let s = study(&["--realism", "thesis"], 24);
    for (axis, thesis) in [("x", 4.144), ("y", 1.944), ("z", 4.319)] {
        within(
            f(&s, &["sigma_estimate_cm", axis, "p50"]),
            thesis,
            axis,
            &s["sigma_estimate_cm"],
        );
    }
    within(
        f(&s, &["sigma_estimate_yaw_deg", "p50"]),
        2.217,
        "yaw",
        &s["sigma_estimate_yaw_deg"],
    );
    // every run is the gate mission, all three gates in order
    for r in s["runs"].as_array().unwrap() {
        assert_eq!(
            r["summary"]["gates_crossed"],
            serde_json::json!([0, 1, 2]),
            "{r}"
        );
    }
}

/// Thesis 4.6.2, hover 4 m in front of the marker (`--scenario hover`, estimate −
/// set-point): σ_y FCF-CF 5.35, FCF-MF 4.01, SCF-MF-2DOF 1.77 cm (Fig. 4.14) and σ_x
/// SCF-MF-2DOF 3.42, SCF-MF-3DOF 2.54 cm (Fig. 4.15: the yaw the 2DOF estimator
/// ignores, 4.19); median over 8 seeds of each variant's hover.
#[test]
fn thesis_profile_hover_is_within_30_percent_of_the_real_flights() {
    let mut y = Vec::new();
    let mut x = Vec::new();
    for (graph, thesis_y, thesis_x) in [
        ("dart10_fcf_cf", Some(5.35), None),
        ("dart10_fcf_mf", Some(4.01), None),
        ("dart11_scf_mf_2dof", Some(1.77), Some(3.42)),
        ("dart12_scf_mf_3dof", None, Some(2.54)),
    ] {
        let s = study(&[graph, "--scenario", "hover", "--realism", "thesis"], 8);
        if let Some(t) = thesis_y {
            let got = f(&s, &["sigma_estimate_cm", "y", "p50"]);
            within(got, t, &format!("{graph} y"), &s["sigma_estimate_cm"]);
            y.push(got);
        }
        if let Some(t) = thesis_x {
            let got = f(&s, &["sigma_estimate_cm", "x", "p50"]);
            within(got, t, &format!("{graph} x"), &s["sigma_estimate_cm"]);
            x.push(got);
        }
    }
    // the thesis's ordering along y: the stabilised camera halves the error
    assert!(y[2] < y[1] / 2.0 && y[1] < y[0], "y: {y:?}");
    // and along x: the yaw gimbal (3DOF) removes the heading error of the 2DOF
    // estimator, by a third in the thesis (3.42 / 2.54 = 1.35)
    assert!(x[0] > 1.2 * x[1], "x: {x:?}");
}
