//! End-to-end tests of `dart detect` and `dart calibrate` on rendered images.

use dart_blocks::camera_model::CameraModel;
use dart_vision::calib::{Board, render_chessboard};
use dart_vision::render::WorldTag;
use dart_vision::testutil::{look_at, render_tag};
use dart_vision::tools::save_gray;
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;

mod common;
use common::dart;

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp("vision-cli", name)
}

#[test]
fn detect_prints_corners_and_poses_as_json() {
    let camera = CameraModel {
        k_ud: 0.1,
        ..CameraModel::default()
    };
    let tag = WorldTag {
        id: 42,
        size: 0.16,
        p_fixed: (0.0, 0.0, 0.0),
        psi: 0.3,
    };
    let pose = look_at(Vector3::new(0.2, 0.1, 1.2), Vector3::zeros(), 0.3);
    let (frame, truth, t, _) = render_tag(camera, tag, &pose, 2.0, 5);
    let img = tmp("tag.png");
    save_gray(img.to_str().unwrap(), 660, 660, &frame.pixels.0).unwrap();
    let cam = tmp("camera.ron");
    std::fs::write(
        &cam,
        "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.1, width: 660, height: 660)",
    )
    .unwrap();
    let (code, out, err) = dart(&[
        "detect",
        img.to_str().unwrap(),
        "--json",
        "--camera",
        cam.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let d = &v[0][0];
    assert_eq!(d["id"], 42, "{out}");
    for (i, c) in truth.iter().enumerate() {
        let x = d["corners"][i][0].as_f64().unwrap();
        let y = d["corners"][i][1].as_f64().unwrap();
        assert!((x - c.x).hypot(y - c.y) < 0.3, "corner {i}: {x} {y} vs {c}");
    }
    let p = &d["p_marker_cam"];
    let p = Vector3::new(
        p[0].as_f64().unwrap(),
        p[1].as_f64().unwrap(),
        p[2].as_f64().unwrap(),
    );
    assert!((p - t).norm() < 3e-3, "{p} vs {t}");
    // both backends, text output
    let (code, out, _) = dart(&["detect", img.to_str().unwrap(), "--backend", "opencv"]);
    assert_eq!(code, 0);
    assert!(out.contains("1 tags") && out.contains("id   42"), "{out}");
    let (code, _, err) = dart(&["detect", "/nonexistent.png"]);
    assert_ne!(code, 0);
    assert!(err.contains("cannot read"), "{err}");
}

#[test]
fn calibrate_writes_a_camera_file_the_model_reads() {
    let truth = CameraModel {
        u0: 332.0,
        v0: 327.0,
        rho_x: 495.0,
        rho_y: 500.0,
        k_ud: 0.08,
        width: 660,
        height: 660,
    };
    let b = Board {
        cols: 9,
        rows: 6,
        square: 0.04,
    };
    let dir = tmp("boards");
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let centre = Vector3::new(0.16, 0.1, 0.0);
    for (i, (ax, ay, az)) in [
        (0.0, 0.0, 0.0),
        (0.4, 0.0, 0.1),
        (-0.4, 0.1, -0.1),
        (0.0, 0.45, 0.2),
        (0.1, -0.45, -0.3),
        (0.3, 0.3, 0.6),
    ]
    .into_iter()
    .enumerate()
    {
        let q = UnitQuaternion::from_euler_angles(ax, ay, az);
        let t = Vector3::new(0.02 * i as f64 - 0.05, 0.01, 0.6) - q * centre;
        let px = render_chessboard(&truth, &b, &q, &t, 1.0, &mut rng);
        let f = dir.join(format!("b{i}.png"));
        save_gray(f.to_str().unwrap(), 660, 660, &px).unwrap();
    }
    let out_file = tmp("cal.ron");
    let (code, out, err) = dart(&[
        "calibrate",
        "--images",
        dir.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.04",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("reprojection RMS"), "{out}");
    let c: CameraModel = ron::from_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
    assert!((c.rho_x - truth.rho_x).abs() < 1.5, "{c:?}");
    assert!((c.u0 - truth.u0).abs() < 1.0, "{c:?}");
    assert!((c.k_ud - truth.k_ud).abs() < 0.005, "{c:?}");
    let (code, _, err) = dart(&[
        "calibrate",
        "--images",
        "/",
        "--board",
        "9",
        "--square",
        "0.04",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("COLSxROWS"), "{err}");
}

#[test]
fn run_rec_writes_the_processed_video() {
    // a closed vision chain: fixed camera pose -> rendered camera -> detector
    let graph = tmp("vision.ron");
    std::fs::write(
        &graph,
        r#"(
    blocks: {
        "pose": (kind: "camera_pose", rate: 30, params: (p_cam_fixed: (0.2, 0.1, 1.5))),
        "camera": (kind: "camera_render", rate: 30, params: (tags: [(id: 5, size: 0.16, p_fixed: (0.0, 0.0, 0.0))])),
        "vision": (kind: "marker_detector", rate: 30),
    },
    wires: ["pose.pose -> camera.pose", "camera.frame -> vision.frame"],
)"#,
    )
    .unwrap();
    let avi = tmp("run.avi");
    let (code, _, err) = dart(&[
        "run",
        graph.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "0.5",
        "--rec",
        avi.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("video frames"), "{err}");
    let n: u64 = err
        .split("wrote ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!((12..=15).contains(&n), "{err}");
    assert!(std::fs::metadata(&avi).unwrap().len() > 10_000);
}
