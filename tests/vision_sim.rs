//! Rendered vision in the closed loop (`dart sim --vision rendered`): the real detector
//! (AprilTag 3 + IPPE) on frames rendered by `camera_render` flies both missions, and
//! agrees with the modelled detections whose noise model `dart vision-fit` fits.

mod common;

use common::{dart, json_f64 as f, sim_json};
use serde_json::Value;

fn sim(args: &[&str]) -> Value {
    let (code, s) = sim_json(args);
    assert_eq!(code, 0, "{s}");
    s
}

/// |a − b| within `rel` of b.
fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b
}

#[test]
fn gate_mission_with_rendered_vision_agrees_with_the_modelled_one() {
    let r = sim(&["--vision", "rendered"]);
    let m = sim(&[]);
    assert_eq!(r["graph"], "dart2_gates_rendered.ron");
    assert_eq!(r["completed"], true, "{r}");
    assert_eq!(r["gates_crossed"], serde_json::json!([0, 1, 2]), "{r}");
    // thesis 5.8, real flights at 0.8 m/s: x 4.144, y 1.944, z 4.319 cm, yaw 2.217 deg
    for (axis, real) in [("x", 4.144), ("y", 1.944), ("z", 4.319)] {
        let sr = f(&r, &["sigma_truth_cm", axis]);
        let sm = f(&m, &["sigma_truth_cm", axis]);
        assert!(sr < real, "{axis}: rendered {sr}");
        // the two simulator modes agree on accuracy
        assert!(close(sr, sm, 0.25), "{axis}: rendered {sr} modelled {sm}");
    }
    let (yr, ym) = (
        f(&r, &["sigma_truth_yaw_deg"]),
        f(&m, &["sigma_truth_yaw_deg"]),
    );
    assert!(yr < 2.217 && close(yr, ym, 0.25), "yaw {yr} {ym}");
    // and on how long the mission takes (no hovering on misdetected gates)
    let (tr, tm) = (f(&r, &["sim_seconds"]), f(&m, &["sim_seconds"]));
    assert!(close(tr, tm, 0.15), "{tr} s vs {tm} s");
}

#[test]
fn line_mission_with_rendered_vision() {
    let r = sim(&["--scenario", "line", "--vision", "rendered"]);
    let m = sim(&["--scenario", "line"]);
    assert_eq!(r["graph"], "dart12_scf_mf_3dof_rendered.ron");
    assert_eq!(r["completed"], true, "{r}");
    for axis in ["x", "y", "z"] {
        let sr = f(&r, &["sigma_truth_cm", axis]);
        assert!(sr < 5.0, "{axis}: {r}");
    }
    // the depth axis (distance to the marker) dominates both; they agree within 30 %
    let (zr, zm) = (
        f(&r, &["sigma_truth_cm", "z"]),
        f(&m, &["sigma_truth_cm", "z"]),
    );
    assert!(close(zr, zm, 0.3), "z: rendered {zr} modelled {zm}");
    let (er, em) = (
        f(&r, &["estimator_rms_error_cm"]),
        f(&m, &["estimator_rms_error_cm"]),
    );
    assert!(
        close(er, em, 0.5),
        "estimator rms: rendered {er} modelled {em}"
    );
}

#[test]
fn chapter_4_rendered_variants_keep_the_thesis_ordering() {
    // 4.6.2 along y: SCF-MF-2DOF beats FCF-MF; with the real detector in the loop too
    let mf = sim(&[
        "dart10_fcf_mf",
        "--scenario",
        "line",
        "--vision",
        "rendered",
    ]);
    let s2 = sim(&[
        "dart11_scf_mf_2dof",
        "--scenario",
        "line",
        "--vision",
        "rendered",
    ]);
    for s in [&mf, &s2] {
        assert_eq!(s["completed"], true, "{s}");
    }
    let y = |s: &Value| f(s, &["sigma_truth_cm", "y"]);
    assert!(y(&s2) < y(&mf), "2dof {} mf {}", y(&s2), y(&mf));
    // the thesis's estimate figures (4.01, 1.77 cm) hold
    assert!(f(&mf, &["sigma_estimate_cm", "y"]) < 4.01, "{mf}");
    assert!(f(&s2, &["sigma_estimate_cm", "y"]) < 1.77, "{s2}");
}

#[test]
fn rendered_vision_needs_a_rendered_variant() {
    let (code, _, err) = dart(&["sim", "sim_hover", "--vision", "rendered"]);
    assert_ne!(code, 0);
    assert!(err.contains("sim_hover_rendered.ron"), "{err}");
    assert!(err.contains("dart2_gates_rendered.ron"), "{err}");
}

#[test]
fn vision_fit_prints_a_noise_table_marker_camera_accepts() {
    let (code, out, err) = dart(&["vision-fit", "--frames", "300", "--seed", "3"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("300 frames"), "{out}");
    let table = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("noise_table: "))
        .and_then(|t| t.strip_suffix(','))
        .unwrap_or_else(|| panic!("{out}"));
    let min_pixels = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("min_pixels: "))
        .and_then(|t| t.strip_suffix(','))
        .and_then(|t| t.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("{out}"));
    // a 0.16 m tag is lost between 10 and 20 px
    assert!((10.0..20.0).contains(&min_pixels), "{min_pixels}");
    // the printed table is a valid marker_camera parameter: the gate mission flies with it
    let noise = format!("camera.noise_table={table}");
    let pixels = format!("camera.min_pixels={min_pixels}");
    let (code, out, err) = dart(&[
        "sim",
        "--duration",
        "4",
        "--param",
        &noise,
        "--param",
        &pixels,
        "--json",
    ]);
    // 1: the mission is not complete after 4 s; 2 would be an error
    assert_eq!(code, 1, "{out}{err}");
    let s: Value = serde_json::from_str(&out).unwrap();
    assert!(f(&s, &["sim_seconds"]) >= 4.0 - 1e-9, "{s}");
    // and a broken one is refused with the parameter's name
    let (code, _, err) = dart(&[
        "sim",
        "--duration",
        "1",
        "--param",
        "camera.noise_table=[(10.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0)]",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("noise_table"), "{err}");
}
