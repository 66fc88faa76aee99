//! End-to-end tests of `dart detect` and `dart calibrate` on rendered images, and of
//! the display sink (`--video`, alias `--rec`, and `--windows`) of `dart run` and
//! `dart sim`.

use dart_blocks::camera_model::CameraModel;
use dart_sim::camera_render::WorldTag;
use dart_sim::scene::{look_at, render_tag};
use dart_vision::calib::{Board, render_chessboard};
use dart_vision::tools::save_gray;
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;

mod common;
use common::{dart, dart_env};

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
        assert!(
            libm::hypot(x - c.x, y - c.y) < 0.3,
            "corner {i}: {x} {y} vs {c}"
        );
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
    assert_eq!(code, 2);
    assert!(
        err.contains("/nonexistent.png: No such file or directory"),
        "{err}"
    );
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

/// A closed vision chain: fixed camera pose -> rendered camera -> detector.
fn vision_graph() -> std::path::PathBuf {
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
    graph
}

/// The number N of "wrote N video frames" on stderr.
fn frames_written(err: &str) -> u64 {
    err.split("wrote ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no frame count in {err}"))
}

#[test]
fn run_video_writes_the_processed_video() {
    let graph = vision_graph();
    let avi = tmp("run.avi");
    let (code, _, err) = dart(&[
        "run",
        graph.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "0.5",
        "--video",
        avi.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    // 30 Hz renderer, 0.5 s: 14 publications, the first without a camera pose
    assert_eq!(frames_written(&err), 13, "{err}");
    assert!(std::fs::metadata(&avi).unwrap().len() > 10_000);
    // real time: same sink, fed on the observer thread; `--rec` (the thesis's name)
    // is the same flag
    let avi = tmp("run-rt.avi");
    let (code, _, err) = dart(&[
        "run",
        graph.to_str().unwrap(),
        "--duration",
        "0.5",
        "--rt-priority",
        "0",
        "--rec",
        avi.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(frames_written(&err), 13, "{err}");
}

#[test]
fn the_video_flag_is_named_apart_from_the_log_flag() {
    // `--video FILE.avi` (alias `--rec`, the thesis's name) next to `--record LOG`
    for cmd in ["run", "sim"] {
        let (code, out, _) = dart(&[cmd, "--help"]);
        assert_eq!(code, 0);
        // the flag's entry: up to the next flag
        let at = out
            .find("--video <FILE.avi>")
            .unwrap_or_else(|| panic!("{cmd}: no --video in {out}"));
        let rest = &out[at + 2..];
        let video = &rest[..rest.find("\n      --").unwrap_or(rest.len())];
        assert!(video.contains("MJPG AVI"), "{video}");
        assert!(video.contains("[alias: --rec]"), "{cmd}: {video}");
        assert!(out.contains("--record <LOG>"), "{cmd}: {out}");
    }
    // an unwritable video is refused before the run, naming the flag
    let (code, _, err) = dart(&["sim", "--duration", "1", "--video", "/"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--video /: is a directory"), "{err}");
}

#[test]
fn sim_rec_writes_the_telemetry_video() {
    // the gate mission has no rendered images: frames are clocked by the markers
    let avi = tmp("sim.avi");
    let (code, _, err) = dart(&["sim", "--duration", "2", "--video", avi.to_str().unwrap()]);
    assert!(code == 0 || code == 1, "{err}"); // 1: mission not complete in 2 s
    let n = frames_written(&err);
    assert!(
        (50..=60).contains(&n),
        "{n} frames of 30 Hz markers in 2 s: {err}"
    );
    assert!(std::fs::metadata(&avi).unwrap().len() > 10_000);
}

#[test]
fn windows_without_a_display_fail_early() {
    let graph = vision_graph();
    let no_display = [("DISPLAY", None), ("WAYLAND_DISPLAY", None)];
    for args in [
        vec!["run", graph.to_str().unwrap(), "--lockstep", "--windows"],
        vec!["run", graph.to_str().unwrap(), "--windows"],
        vec!["sim", "--duration", "1", "--windows"],
    ] {
        let (code, out, err) = dart_env(&args, &no_display);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert!(err.contains("neither DISPLAY nor WAYLAND_DISPLAY"), "{err}");
        assert!(!err.contains("panicked") && out.is_empty(), "{out}{err}");
    }
    // a local display nobody serves
    let dead = [("DISPLAY", Some(":987")), ("WAYLAND_DISPLAY", None)];
    let (code, _, err) = dart_env(
        &["run", graph.to_str().unwrap(), "--lockstep", "--windows"],
        &dead,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no X server answers on /tmp/.X11-unix/X987"),
        "{err}"
    );
}

#[test]
fn windows_show_every_frame_on_xvfb() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let Ok(mut xvfb) = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "800x800x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
    else {
        println!("SKIPPED windows_show_every_frame_on_xvfb: Xvfb is not installed");
        return;
    };
    let mut line = String::new();
    BufReader::new(xvfb.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let display = format!(":{}", line.trim());
    let graph = vision_graph();
    let avi = tmp("windows.avi");
    let env = [
        ("DISPLAY", Some(display.as_str())),
        ("WAYLAND_DISPLAY", None),
    ];
    let (code, _, err) = dart_env(
        &[
            "run",
            graph.to_str().unwrap(),
            "--lockstep",
            "--duration",
            "0.5",
            "--windows",
            "--video",
            avi.to_str().unwrap(),
        ],
        &env,
    );
    let _ = xvfb.kill();
    let _ = xvfb.wait();
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("showed 13 frames in the display window"),
        "{err}"
    );
    assert_eq!(frames_written(&err), 13, "{err}");
}

#[test]
fn strict_real_time_run_fails_when_not_reproducible() {
    // a 120 Hz camera whose frames (a tag filling half the image, 0.4 m away) take
    // tens of milliseconds to render: every release overruns its 8.3 ms deadline
    let g = tmp("overrun.ron");
    std::fs::write(
        &g,
        r#"(
    blocks: {
        "pose": (kind: "camera_pose", rate: 120, params: (p_cam_fixed: (0.0, 0.0, 0.4))),
        "render": (kind: "camera_render", rate: 120),
        "detector": (kind: "marker_detector", rate: 120),
    },
    wires: ["pose.pose -> render.pose", "render.frame -> detector.frame"],
)"#,
    )
    .unwrap();
    let g = g.to_str().unwrap();
    let args = ["run", g, "--duration", "0.25", "--rt-priority", "0"];
    let (code, _, err) = dart(&args);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("NOT REPRODUCIBLE"), "{err}");
    let strict = [&args[..], &["--strict"]].concat();
    let (code, _, err) = dart(&strict);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("--strict: the run was not reproducible"),
        "{err}"
    );
    // lockstep is reproducible by construction
    let (code, _, err) = dart(&["run", g, "--duration", "0.1", "--lockstep", "--strict"]);
    assert_eq!(code, 0, "{err}");
}
