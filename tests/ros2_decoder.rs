//! Recorded missions decode message for message in the reference ROS 2 decoder
//! (`mcap-ros2-support`, the Python package that the `mcap` tools and Foxglove's ROS 2
//! support follow), and every decoded value equals `dart log export`'s CSV: the
//! schemas are valid ROS 2 definitions and describe exactly the CDR bytes DART writes.
//!
//! The decoder runs in `tests/ros2_decode.py`, with the Python that `cargo xtask setup`
//! prepares (`target/py-tools`, or `DART_PYTHON`, or a `python3` that has the
//! packages). Without one the test fails when `DART_PYTHON` is set (as `cargo xtask
//! test`, hence CI, sets it) or under `CI`, and is skipped, loudly, elsewhere.

mod common;
use common::{dart, tmp};
use std::path::{Path, PathBuf};
use std::process::Command;

fn has_decoder(py: &Path) -> bool {
    Command::new(py)
        .args(["-c", "import mcap, mcap_ros2.decoder"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The Python with `mcap` and `mcap-ros2-support`, if any.
fn python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("DART_PYTHON") {
        // named: that one or none
        let p = PathBuf::from(p);
        return has_decoder(&p).then_some(p);
    }
    candidates.push(root.join("target/py-tools/bin/python3"));
    candidates.push("python3".into());
    candidates.into_iter().find(|p| has_decoder(p))
}

fn decodes_and_equals_the_export(name: &str, run: &[&str]) {
    let Some(py) = python() else {
        let msg = "the Python packages `mcap` and `mcap-ros2-support` are not installed \
                   (or not in DART_PYTHON): run `cargo xtask setup` (or set DART_PYTHON to a \
                   python3 that has them)";
        if std::env::var_os("CI").is_some() || std::env::var_os("DART_PYTHON").is_some() {
            panic!("{msg}");
        }
        eprintln!("SKIPPED {name}: {msg}");
        return;
    };
    let log = tmp("ros2", &format!("{name}.mcap"));
    let csv = tmp("ros2", &format!("{name}_csv"));
    let log_s = log.to_str().unwrap();
    let mut args = run.to_vec();
    args.extend(["--record", log_s]);
    let (code, out, err) = dart(&args);
    assert_eq!(code, 0, "{out}{err}");
    let (code, out, err) = dart(&["log", "export", log_s, "--csv", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    let exported: u64 = out
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_decode.py");
    let o = Command::new(&py)
        .arg(&script)
        .arg(&log)
        .arg(&csv)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{name}: {said}");
    // the decoder saw every exported message
    assert!(
        said.starts_with(&format!("decoded {exported} messages")),
        "{name}: exported {exported}: {said}"
    );
    eprintln!("{name}: {said}");
    let _ = std::fs::remove_dir_all(&csv);
    let _ = std::fs::remove_file(&log);
}

/// The gate mission with rendered vision: camera frames (`uint8[435600]`), tag corners
/// (arrays of structs of arrays of vectors), detections (an array of messages), the RC
/// and serial-link types, the mixer, the supervisor.
#[test]
fn rendered_gate_mission_decodes_in_the_ros2_decoder() {
    decodes_and_equals_the_export(
        "gates_rendered",
        &[
            "run",
            "dart2_gates_rendered",
            "--lockstep",
            "--seed",
            "3",
            "--duration",
            "0.4",
        ],
    );
}

/// A chapter 4 variant: IMU, attitude filter, latency filter, SCF position estimator.
#[test]
fn line_mission_decodes_in_the_ros2_decoder() {
    decodes_and_equals_the_export(
        "line_3dof",
        &[
            "run",
            "dart12_scf_mf_3dof",
            "--lockstep",
            "--seed",
            "3",
            "--duration",
            "1.5",
        ],
    );
}

/// A log of the old form (flat schema, recorded before the schemas were nested) still
/// exports: the tools decode through the log's graph, not its schema text.
#[test]
fn old_form_golden_logs_export_too() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden/dart10_fcf_cf.mcap");
    let csv = tmp("ros2", "golden_csv");
    let (code, out, err) = dart(&[
        "log",
        "export",
        golden.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--wires",
        "plant.state,imu.imu",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let text = std::fs::read_to_string(csv.join("plant.state.csv")).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("tick,time_s,state.p_fixed.x,"),
        "{header}"
    );
    // 4 s at the plant's 1000 Hz, the first publication 1 ms after the start
    assert_eq!(text.lines().count(), 1 + 3999, "{out}");
    let _ = std::fs::remove_dir_all(&csv);
}
