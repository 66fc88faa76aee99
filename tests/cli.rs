//! End-to-end tests of the `dart` command line.

mod common;
use common::dart;

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp("cli", name)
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
            -g * libm::sin(roll),
            -g * libm::cos(roll)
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
    // the attitude, then the health counters (bad_gyro, bad_accel, ...): never written
    // on clean data, so their cells stay empty
    let health: Vec<String> = (0..8).map(|i| format!("health.counts.{i}")).collect();
    assert_eq!(
        lines.next().unwrap(),
        format!(
            "attitude.q.w,attitude.q.x,attitude.q.y,attitude.q.z,{}",
            health.join(",")
        )
    );
    let cells: Vec<&str> = lines.last().unwrap().split(',').collect();
    assert_eq!(cells[4..], [""; 8]);
    let last: Vec<f64> = cells[..4].iter().map(|c| c.parse().unwrap()).collect();
    // q = (cos 15°, sin 15°, 0, 0)
    assert!(
        (last[0] - libm::cos(15f64.to_radians())).abs() < 1e-3,
        "{last:?}"
    );
    assert!(
        (last[1] - libm::sin(15f64.to_radians())).abs() < 1e-3,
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
fn real_time_options_are_validated() {
    // without --lockstep the run is real time; bad options are errors, not panics
    let (code, _, err) = dart(&["run", "example_hover", "--cpu", "4096", "--duration", "0.1"]);
    assert_eq!(code, 2);
    assert!(err.contains("CPU 4096"), "{err}");
    let (code, _, err) = dart(&["run", "example_hover", "--rt-priority", "100"]);
    assert_eq!(code, 2, "{err}");
}

#[test]
fn real_time_run_records_a_log_that_replays_bit_for_bit() {
    let log = tmp("rt.mcap");
    let (code, _, err) = dart(&[
        "run",
        "example_hover",
        "--duration",
        "0.5",
        "--rt-priority",
        "10",
        "--record",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("thread    22 Hz (target)"), "{err}");
    assert!(err.contains("release jitter"), "{err}");
    // 22 Hz over 0.5 s (11 ticks): releases at ticks 0..=10, published at 1..=11, and
    // the one at tick 11 is past the end
    let (code, out, _) = dart(&["replay", log.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("10 source samples fed"), "{out}");
}

#[test]
fn graph_check_rta_meets_and_misses_with_declared_wcet() {
    let g = |w100: &str| {
        format!(
            "(\n  blocks: {{\n    \"a\": (kind: \"hover\", rate: 200, wcet: 0.003),\n    \"b\": (kind: \"hover\", rate: 100, wcet: {w100}),\n  }},\n)\n"
        )
    };
    // R_b = 4 ms + ceil(R_b / 5 ms) 3 ms: 7 -> 10 -> 10 = D (margin 0)
    let ok = tmp("rta_ok.ron");
    std::fs::write(&ok, g("0.004")).unwrap();
    let (code, out, _) = dart(&["graph", "check", "--rta", ok.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("schedulable: every deadline is met"), "{out}");
    assert!(
        out.lines()
            .any(|l| l.contains(" b ") && l.contains("10000.0") && l.contains(" 0.0 ")),
        "{out}"
    );
    // 4.5 ms: 7.5 -> 10.5 > 10 ms
    let bad = tmp("rta_bad.ron");
    std::fs::write(&bad, g("0.0045")).unwrap();
    let (code, out, _) = dart(&["graph", "check", "--rta", bad.to_str().unwrap()]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("MISSES its deadline"), "{out}");
    assert!(out.contains("NOT schedulable"), "{out}");
    // without wcet: calibrated by a lockstep run
    let (code, out, _) = dart(&[
        "graph",
        "check",
        "--rta",
        "--calibrate",
        "0.5",
        "example_hover",
    ]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("measured WCET"), "{out}");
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

#[test]
fn graph_check_reads_are_bounded() {
    // /dev/zero never ends: a bounded read says so instead of growing to gigabytes
    let (code, out, _) = dart(&["graph", "check", "/dev/zero"]);
    assert_eq!(code, 1);
    assert_eq!(
        out.trim(),
        "error: cannot read `/dev/zero`: larger than 1 MiB, the most a graph file may have"
    );
}

#[test]
fn a_partial_base_does_not_run() {
    let (code, out, _) = dart(&["graph", "check", "dart2_nav"]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("partial: a base meant to be included"),
        "{out}"
    );
    for args in [
        &["run", "dart2_nav", "--lockstep", "--duration", "1"][..],
        &["run", "dart1_nav.ron", "--duration", "1"],
        &["sim", "dart2_nav.ron", "--duration", "1"],
    ] {
        let (code, _, err) = dart(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(
            err.contains("is a partial graph (`partial: true`): a base meant to be included"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn durations_are_checked_when_converted_to_ticks() {
    for (args, says) in [
        (
            &["run", "example_hover", "--lockstep", "--duration", "1e19"][..],
            "--duration: 1e19 s is longer than the longest logical time, 1e9 s",
        ),
        (
            &["run", "example_hover", "--lockstep", "--duration", "0.001"],
            "--duration 0.001: shorter than one base tick (1/22 s)",
        ),
        (
            &["sim", "--duration", "1e19"],
            "--duration: 1e19 s is longer than the longest logical time",
        ),
    ] {
        let (code, _, err) = dart(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// `dart graph expand` of the DART-1.2 line mission (four levels of includes, kind
/// swaps, overrides, placement) is one file that checks, and a run of it records a
/// log identical byte for byte to a run of the original (the log stores the merged
/// text, which is a fixed point).
#[test]
fn graph_expand_prints_a_graph_that_runs_identically() {
    let (code, merged, err) = dart(&["graph", "expand", "dart12_scf_mf_3dof"]);
    assert_eq!(code, 0, "{err}");
    assert!(!merged.contains("include:"), "{merged}");
    assert!(merged.contains("\"estimator\": (kind: \"scf_mf_3dof\", rate: 200, process: \"nav\""));
    assert!(merged.contains("\"camera\": (kind: \"marker_camera\", rate: 30, process: \"vision\""));
    let file = tmp("expanded.ron");
    std::fs::write(&file, &merged).unwrap();
    let f = file.to_str().unwrap();
    let (code, out, _) = dart(&["graph", "check", f]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("ok (13 blocks, 19 wires, base tick 33000 Hz; processes nav, sim, vision, 8 wires between them)"),
        "{out}"
    );
    let (code, again, _) = dart(&["graph", "expand", f]);
    assert_eq!(code, 0);
    assert_eq!(again, merged, "expanding the expansion changes nothing");
    let (a, b) = (tmp("original.mcap"), tmp("expanded.mcap"));
    for (g, log) in [("dart12_scf_mf_3dof", &a), (f, &b)] {
        let run = ["run", g, "--lockstep", "--seed", "3", "--duration", "2"];
        let (code, _, err) = dart(&[&run[..], &["--record", log.to_str().unwrap()]].concat());
        assert_eq!(code, 0, "{err}");
    }
    assert!(
        std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
        "the logs differ"
    );
    // overrides apply too, and a graph with errors is not expanded
    let (code, out, _) = dart(&[
        "graph",
        "expand",
        "example_hover",
        "--param",
        "target.p_fixed=(1.0, 2.0, 3.0)",
    ]);
    assert_eq!(code, 0);
    assert!(out.contains("params: (p_fixed: (1.0, 2.0, 3.0))"), "{out}");
    let (code, _, err) = dart(&[
        "graph",
        "expand",
        "example_hover",
        "--param",
        "target.nope=1",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown parameter `nope` for `hover`"),
        "{err}"
    );
}

#[test]
fn graph_dot_draws_one_cluster_per_process() {
    let (code, out, _) = dart(&["graph", "dot", "dart2_gates"]);
    assert_eq!(code, 0);
    for p in ["nav", "sim", "vision"] {
        assert_eq!(
            out.matches(&format!("label=\"process {p}\"")).count(),
            1,
            "{out}"
        );
    }
    // 8 of the 17 wires cross processes; t265 (sim) -> planner (nav) is one of them
    assert_eq!(
        out.matches("style=\"dashed,bold\", color=red").count(),
        8,
        "{out}"
    );
    assert!(
        out.contains("\"t265\" -> \"planner\" [label=\"pose -> pose\\nPose\", style=\"dashed,bold\", color=red];"),
        "{out}"
    );
    assert!(
        out.contains("\"planner\" -> \"control\" [label=\"setpoint -> setpoint\\nSetpoint\"];"),
        "{out}"
    );
}
