//! Faults in the loop (docs/faults.md): each `--fault` kind flown in the simulator, its
//! defined safe behaviour asserted from the `--json` report and the mission outcome,
//! and a faulted run recorded and replayed bit for bit.

mod common;

use common::{json_f64 as f, sim_json};
use serde_json::Value;

/// Flies `args` with `--json`; returns the summary and its one fault report.
fn faulted(args: &[&str]) -> (Value, Value) {
    let (code, s) = sim_json(args);
    assert!(code == 0 || code == 1, "{s}");
    let faults = s["faults"].as_array().unwrap_or_else(|| panic!("{s}"));
    assert_eq!(faults.len(), 1, "{s}");
    let r = faults[0].clone();
    (s, r)
}

fn actions(r: &Value) -> Vec<String> {
    r["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect()
}

fn detected(r: &Value) -> (f64, String) {
    (
        r["detected_at_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("not detected: {r}")),
        r["detected_by"].as_str().unwrap().to_string(),
    )
}

// ---- DART-2 gate mission (T265 closes the loop) --------------------------------------

#[test]
fn t265_tracking_loss_holds_and_the_mission_completes() {
    let (s, r) = faulted(&["--fault", "t265-lost@12+1"]);
    let (t, by) = detected(&r);
    // the first control release after the onset (22 Hz) sees the invalid pose
    assert!((12.0..12.0 + 2.0 / 22.0 + 0.01).contains(&t), "{r}");
    assert_eq!(by, "control.held_steps", "{r}");
    assert!(actions(&r).contains(&"hold".to_string()), "{r}");
    assert_eq!(r["ground_contact"], false, "{r}");
    // level with the trim for 1 s at 0.8 m/s: the drone coasts on, drag slows it
    assert!(f(&r, &["max_deviation_cm"]) < 100.0, "{r}");
    assert_eq!(s["completed"], true, "{s}");
    assert_eq!(s["gates_crossed"], serde_json::json!([0, 1, 2]));
}

#[test]
fn mixer_link_loss_hands_back_to_the_pilot_with_the_buzzer() {
    let (s, r) = faulted(&["--fault", "link-loss@12", "--duration", "18"]);
    let (t, by) = detected(&r);
    // the mixer's timeout is 0.2 s after the last frame (44 Hz from the cyber-pilot)
    assert!(t > 12.0 + 0.2 - 0.03 && t < 12.0 + 0.2 + 0.03, "{r}");
    assert_eq!(by, "mixer failsafe", "{r}");
    assert!(
        actions(&r).contains(&"mixer failsafe (pilot, buzzer)".to_string()),
        "{r}"
    );
    // the pilot's centred sticks at hover throttle: the drone does not fall
    assert_eq!(r["ground_contact"], false, "{r}");
    assert_eq!(s["completed"], false, "{s}");
}

#[test]
fn mixer_link_corruption_is_rejected_by_the_crc_then_failsafe() {
    let (_, r) = faulted(&["--fault", "link-corrupt@12+2", "--duration", "18"]);
    let (t, by) = detected(&r);
    assert!(t < 12.05, "{r}");
    assert!(by.starts_with("fault_link_rx."), "{r}");
    let a = actions(&r);
    assert!(a.contains(&"rejected".to_string()), "{r}");
    assert!(
        a.contains(&"mixer failsafe (pilot, buzzer)".to_string()),
        "{r}"
    );
}

#[test]
fn receiver_failsafe_goes_manual() {
    let (_, r) = faulted(&["--fault", "rx-failsafe@12+0.5", "--duration", "16"]);
    let (t, _) = detected(&r);
    assert!(t < 12.1, "{r}");
    let a = actions(&r);
    assert!(a.contains(&"pilot failsafe (manual)".to_string()), "{r}");
    assert!(a.contains(&"manual".to_string()), "{r}");
}

#[test]
fn pilot_takeover_goes_manual_and_the_mission_resumes() {
    let (s, r) = faulted(&["--fault", "takeover@12+2"]);
    let (t, by) = detected(&r);
    assert!(t < 12.1, "{r}");
    assert_eq!(by, "flight mode manual", "{r}");
    assert_eq!(actions(&r), vec!["manual".to_string()], "{r}");
    assert_eq!(r["ground_contact"], false, "{r}");
    assert_eq!(s["completed"], true, "{s}");
}

#[test]
fn receiver_failsafe_drops_by_default_and_lands_when_configured() {
    // Betaflight's default stage 2 (DROP): motors at failsafe_throttle 0, a fall
    let (_, r) = faulted(&["--fault", "rx-failsafe@12", "--duration", "16"]);
    let t = r["ground_contact_at_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{r}"));
    // from 1 m above the ground: sqrt(2 h / g) = 0.45 s of free fall, plus the spin-down
    assert!(t > 12.3 && t < 13.5, "{r}");
    assert!(f(&r, &["touchdown_speed_m_s"]) > 3.0, "{r}");
    // LANDING: level at 0.27 (hover 0.29) for 6 s, then motors off: a slow descent
    let (_, r) = faulted(&[
        "--fault",
        "rx-failsafe@12",
        "--duration",
        "20",
        "--param",
        "fc.failsafe_throttle=0.27",
        "--param",
        "fc.failsafe_landing_time=6",
    ]);
    let t = r["ground_contact_at_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{r}"));
    assert!(t > 13.0 && t < 18.0, "{r}");
    assert!(f(&r, &["touchdown_speed_m_s"]) < 1.0, "{r}");
}

#[test]
fn t265_jump_is_followed_and_bounded() {
    let (_, r) = faulted(&["--fault", "t265-jump@12", "--duration", "20"]);
    // nothing in the stack can tell a relocalisation from a move
    assert!(r["detected_at_s"].is_null(), "{r}");
    assert_eq!(r["ground_contact"], false, "{r}");
    // the controller moves the truth by the jump, |(0.3, 0, 0.3)| = 42 cm, away from
    // the set-point (plus the tracking error of the moment)
    let d = f(&r, &["max_deviation_cm"]);
    assert!(d > 35.0 && d < 80.0, "{r}");
}

// ---- DART-1.2 line (IMU, markers, estimator) ------------------------------------------

fn line(fault: &str) -> (Value, Value) {
    faulted(&["dart12_scf_mf_3dof", "--fault", fault])
}

#[test]
fn marker_occlusion_holds_after_the_estimators_timeout() {
    let (s, r) = line("occlusion@8+1");
    let (t, by) = detected(&r);
    // last frame captured before 8 s arrives 0.2 s later; the estimator holds its last
    // position for hold_timeout 0.5 s, then the next control release (22 Hz) holds
    assert!(t > 8.2 + 0.5 && t < 8.2 + 0.5 + 0.1, "{r}");
    assert_eq!(by, "control.held_steps", "{r}");
    assert_eq!(actions(&r), vec!["hold".to_string()], "{r}");
    assert!(f(&r, &["max_deviation_cm"]) < 10.0, "{r}");
    assert_eq!(s["completed"], true, "{s}");
}

#[test]
fn camera_stall_holds() {
    let (s, r) = line("camera-stall@8+1");
    let (t, by) = detected(&r);
    // no frame after 8 s: the camera's wire goes stale two frame periods (30 Hz) after
    // its last sample (`Io::is_stale`, the same rule that catches a dead vision process,
    // docs/multiprocess.md), which is sooner than the estimator's hold_timeout (0.5 s);
    // the control routine holds at one of the next two control releases (22 Hz)
    assert!(t > 8.0 && t <= 8.0 + 2.0 / 30.0 + 2.0 / 22.0 + 1e-9, "{r}");
    assert_eq!(by, "control.held_steps", "{r}");
    assert!(actions(&r).contains(&"hold".to_string()), "{r}");
    assert!(f(&r, &["max_deviation_cm"]) < 10.0, "{r}");
    assert_eq!(s["completed"], true, "{s}");
}

#[test]
fn imu_nan_is_rejected_and_counted() {
    let (s, r) = line("imu-nan@8+0.5");
    let (t, by) = detected(&r);
    assert!((8.0..8.011).contains(&t), "{r}");
    assert_eq!(by, "attitude.bad_gyro", "{r}");
    assert_eq!(actions(&r), vec!["rejected".to_string()], "{r}");
    assert!(f(&r, &["max_deviation_cm"]) < 10.0, "{r}");
    assert_eq!(s["completed"], true, "{s}");
}

#[test]
fn plausible_sensor_faults_are_absorbed() {
    let (_, nominal) = sim_json(&["dart12_scf_mf_3dof"]);
    for (fault, bound_cm) in [
        ("imu-freeze@8+0.5", 10.0),
        ("imu-bias@8", 20.0),
        ("imu-accel-bias@8", 10.0),
        ("flips@8+2", 10.0),
    ] {
        let (s, r) = line(fault);
        // the fault changes the flight ...
        assert_ne!(s["sigma_truth_cm"], nominal["sigma_truth_cm"], "{fault}");
        // ... within bounds, and the mission completes
        assert!(f(&r, &["max_deviation_cm"]) < bound_cm, "{fault}: {r}");
        assert_eq!(r["ground_contact"], false, "{fault}: {r}");
        assert_eq!(s["completed"], true, "{fault}: {s}");
    }
}

// ---- a faulted run is an ordinary, replayable run -------------------------------------

#[test]
fn a_faulted_run_replays_bit_for_bit_and_differs_from_the_nominal_one() {
    let log = common::tmp("faults", "faulted.mcap");
    let log = log.to_str().unwrap();
    let args = [
        "--fault",
        "link-corrupt@5+1",
        "--fault",
        "t265-lost@6+0.5",
        "--duration",
        "9",
    ];
    let mut with_rec = args.to_vec();
    with_rec.extend(["--record", log]);
    let (_, a) = sim_json(&with_rec);
    let (_, b) = sim_json(&args);
    assert_eq!(a["faults"], b["faults"], "same seed, same faulted flight");
    assert_eq!(a["sigma_truth_cm"], b["sigma_truth_cm"]);
    let (_, nominal) = sim_json(&["--duration", "9"]);
    assert_ne!(a["sigma_truth_cm"], nominal["sigma_truth_cm"]);
    let (code, out, err) = common::dart(&["replay", log]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("replay ok"), "{out}");
    let _ = std::fs::remove_file(log);
}

#[test]
fn bad_faults_are_input_errors() {
    for (arg, says) in [
        ("gremlin@3", "unknown fault kind"),
        ("imu-nan@-1", "onset"),
        ("imu-nan@1+0", "duration of 0"),
    ] {
        let (code, _, err) = common::dart(&["sim", "--fault", arg, "--duration", "1"]);
        assert_eq!(code, 2, "{arg}: {err}");
        assert!(err.contains(says), "{arg}: {err}");
    }
    // the gate graph has no IMU block
    let (code, _, err) = common::dart(&["sim", "--fault", "imu-nan@1", "--duration", "2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no `imu_sensor` block"), "{err}");
    let (code, _, err) = common::dart(&[
        "sim",
        "--fault",
        "t265-lost@1",
        "--param",
        "t265.faults=[]",
        "--duration",
        "2",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("both set the faults"), "{err}");
    // a fault that would start at or after the end of the run is refused, not "not detected"
    let (code, _, err) = common::dart(&["sim", "--fault", "imu-nan@1", "--duration", "1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("starts after the run ends"), "{err}");
}
