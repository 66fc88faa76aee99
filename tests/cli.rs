//! End-to-end tests of the `dart` command line.

use std::process::Command;

fn dart(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dart-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn graph_check_reports_file_line_col_and_exit_codes() {
    let good = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/graphs/files/example_hover.ron"
    );
    let (code, out, _) = dart(&["graph", "check", good]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("ok (1 blocks"), "{out}");

    let bad = tmp("bad.ron");
    std::fs::write(
        &bad,
        "(\n  blocks: {\n    \"t\": (kind: \"hoover\"),\n  },\n)\n",
    )
    .unwrap();
    let (code, out, _) = dart(&["graph", "check", good, bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    let line = out.lines().find(|l| l.contains("error:")).unwrap();
    assert_eq!(
        line,
        format!(
            "{}:3:18: error: unknown block kind `hoover` (did you mean `hover`?); `dart blocks` lists them",
            bad.display()
        )
    );
}

#[test]
fn graph_dot_draws_blocks_and_rates() {
    let (code, out, _) = dart(&["graph", "dot", "example_hover"]);
    assert_eq!(code, 0);
    assert!(out.starts_with("digraph dart {"));
    assert!(
        out.contains("\"target\" [label=\"target|hover\\n22 Hz\"]"),
        "{out}"
    );
}

#[test]
fn blocks_json_lists_ports_columns_and_params() {
    let (code, out, _) = dart(&["blocks", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let m = v
        .as_array()
        .unwrap()
        .iter()
        .find(|b| b["kind"] == "madgwick")
        .unwrap();
    assert_eq!(m["inputs"][0]["name"], "imu");
    assert_eq!(m["inputs"][0]["columns"][0], "gyro.x");
    assert_eq!(
        m["outputs"][0]["columns"],
        serde_json::json!(["q.w", "q.x", "q.y", "q.z"])
    );
    let (code, _, err) = dart(&["blocks", "madgwik"]);
    assert_eq!(code, 2);
    assert!(err.contains("did you mean `madgwick`?"), "{err}");
}

#[test]
fn block_runs_madgwick_over_a_csv() {
    // a body rolled by 30 degrees at rest: specific force (0, -g sin30, -g cos30) in FRD
    let g = 9.80665_f64;
    let roll = 30f64.to_radians();
    let input = tmp("imu.csv");
    let mut s =
        String::from("t,imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n");
    for k in 0..400 {
        s.push_str(&format!(
            "{},0,0,0,0,{},{}\n",
            k as f64 / 200.0,
            -g * roll.sin(),
            -g * roll.cos()
        ));
    }
    std::fs::write(&input, s).unwrap();
    let output = tmp("att.csv");
    let (code, _, err) = dart(&[
        "block",
        "madgwick",
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&output).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "attitude.q.w,attitude.q.x,attitude.q.y,attitude.q.z"
    );
    let last: Vec<f64> = lines
        .last()
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    // q = (cos 15°, sin 15°, 0, 0)
    assert!(
        (last[0] - 15f64.to_radians().cos()).abs() < 1e-3,
        "{last:?}"
    );
    assert!(
        (last[1] - 15f64.to_radians().sin()).abs() < 1e-3,
        "{last:?}"
    );
    assert!(last[2].abs() < 1e-3 && last[3].abs() < 1e-3, "{last:?}");
    // a bad cell names line and column
    std::fs::write(&input, "imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n0,0,0,0,0,-9.8\n0,x,0,0,0,-9.8\n").unwrap();
    let (code, _, err) = dart(&[
        "block",
        "madgwick",
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("imu.csv:3: column `imu.gyro.y`: `x` is not a number"),
        "{err}"
    );
}

#[test]
fn run_record_and_replay_round_trip() {
    let log = tmp("hover.mcap");
    let (code, _, err) = dart(&[
        "run",
        "example_hover",
        "--lockstep",
        "--duration",
        "2",
        "--record",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = dart(&["replay", log.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("replay ok"), "{out}");
    // a damaged log is an error, not a panic
    let bytes = std::fs::read(&log).unwrap();
    let cut = tmp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (code, _, err) = dart(&["replay", cut.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("not a readable DART log"), "{err}");
}

#[test]
fn run_without_lockstep_explains_itself() {
    let (code, _, err) = dart(&["run", "example_hover"]);
    assert_eq!(code, 2);
    assert!(err.contains("--lockstep"), "{err}");
}

#[test]
fn every_built_in_graph_checks() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/graphs/files");
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path().display().to_string())
        .filter(|p| p.ends_with(".ron"))
        .collect();
    files.sort();
    assert!(files.len() >= 10);
    let args: Vec<&str> = std::iter::once("graph")
        .chain(std::iter::once("check"))
        .chain(files.iter().map(String::as_str))
        .collect();
    let (code, out, _) = dart(&args);
    assert_eq!(code, 0, "{out}");
    assert_eq!(
        out.lines().filter(|l| l.contains(": ok (")).count(),
        files.len()
    );
}
