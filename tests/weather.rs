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

/// Thesis 5.8, the gate mission at 0.8 m/s (estimate − set-point, which is what the
/// thesis's table reports): x 4.144, y 1.944, z 4.319 cm, yaw 2.217°.
#[test]
fn thesis_profile_gate_mission_is_within_30_percent_of_the_real_flights() {
    let seeds = ["1", "2", "3", "4", "5", "6"];
    let mut sum = [0.0; 4];
    for seed in seeds {
        let (code, s) = sim_json(&["--realism", "thesis", "--seed", seed]);
        assert_eq!(code, 0, "seed {seed}: {s}");
        assert_eq!(s["completed"], true, "seed {seed}: {s}");
        assert_eq!(s["gates_crossed"], serde_json::json!([0, 1, 2]));
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            sum[k] += f(&s, &["sigma_estimate_cm", axis]);
        }
        sum[3] += f(&s, &["sigma_estimate_yaw_deg"]);
    }
    let n = seeds.len() as f64;
    let mean = Value::from(sum.iter().map(|v| v / n).collect::<Vec<_>>());
    for (k, (axis, thesis)) in [("x", 4.144), ("y", 1.944), ("z", 4.319), ("yaw", 2.217)]
        .iter()
        .enumerate()
    {
        within(sum[k] / n, *thesis, axis, &mean);
    }
}

/// Thesis 4.6.2, hover 4 m in front of the marker (estimate − set-point): σ_y FCF-CF
/// 5.35, FCF-MF 4.01, SCF-MF-2DOF 1.77 cm; σ_x SCF-MF-2DOF 3.42, SCF-MF-3DOF 2.54 cm.
/// The line's hover phase, held for 60 s (the line starts later than the flight ends).
#[test]
fn thesis_profile_hover_is_within_30_percent_of_the_real_flights() {
    let hover = |graph: &str, seed: &str| -> Value {
        let (_, s) = sim_json(&[
            graph,
            "--realism",
            "thesis",
            "--seed",
            seed,
            "--duration",
            "60",
            "--param",
            "trajectory.start_time=1000.0",
        ]);
        s
    };
    let cases: [(&str, &str, f64); 5] = [
        ("dart10_fcf_cf", "y", 5.35),
        ("dart10_fcf_mf", "y", 4.01),
        ("dart11_scf_mf_2dof", "y", 1.77),
        ("dart11_scf_mf_2dof", "x", 3.42),
        ("dart12_scf_mf_3dof", "x", 2.54),
    ];
    let mut cache: Vec<(String, Value)> = Vec::new();
    for (graph, axis, thesis) in cases {
        let mut sum = 0.0;
        for seed in ["1", "2", "3"] {
            let key = format!("{graph}/{seed}");
            let s = match cache.iter().find(|(k, _)| *k == key) {
                Some((_, s)) => s.clone(),
                None => {
                    let s = hover(graph, seed);
                    cache.push((key, s.clone()));
                    s
                }
            };
            // hovering the whole flight: no crash, no ground contact, statistics in
            assert!(f(&s, &["samples"]) > 1000.0, "{graph}: {s}");
            sum += f(&s, &["sigma_estimate_cm", axis]);
        }
        within(sum / 3.0, thesis, &format!("{graph} {axis}"), &Value::Null);
    }
}
