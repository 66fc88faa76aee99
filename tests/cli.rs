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
    // sim_hover: blocks with inputs, re-executed and compared (example_hover's one
    // block is a source: its replay compares nothing, which is not "ok")
    let (code, _, err) = dart(&[
        "run",
        "sim_hover",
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
    // its one block is a source: fed, nothing re-executed, so nothing to compare
    let (code, out, err) = dart(&["replay", log.to_str().unwrap()]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains("nothing to compare") && err.contains("(10 source samples fed"),
        "{err}"
    );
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
    // the file of shared values (graphs/files/shared.ron) says what it holds
    assert!(
        out.contains(
            "shared.ron: ok (named values only: camera, drone_camera, marker_world, gate_world)"
        ),
        "{out}"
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

/// The SBUS frame of 16 channels (µs) as the thesis packs it (3.4.3), written bit by
/// bit from the table of blocks/src/sbus.rs: raw = ceil(8 (us - 880) / 5), bit b of
/// channel i is bit (11 i + b) mod 8 of byte 1 + (11 i + b) / 8; byte 23 the flags
/// (failsafe: bit 3), byte 24 the footer 0x00.
fn sbus_frame(us: &[u16; 16], failsafe: bool) -> [u8; 25] {
    let mut f = [0u8; 25];
    f[0] = 0x0F;
    for (i, &u) in us.iter().enumerate() {
        let raw = (8 * (u32::from(u) - 880)).div_ceil(5);
        for b in 0..11 {
            if raw >> b & 1 == 1 {
                let bit = 11 * i + b;
                f[1 + bit / 8] |= 1 << (bit % 8);
            }
        }
    }
    f[23] = if failsafe { 1 << 3 } else { 0 };
    f
}

#[test]
fn block_writes_byte_fields_as_hex_and_reads_them_back() {
    // `dart block sbus_encode` wrote the frame bytes as NaN
    let mut text: String = (0..16).map(|i| format!("rc.us.{i},")).collect();
    text.push_str("rc.count,rc.failsafe\n");
    let mut rows = vec![];
    for k in 0..6u16 {
        let us: [u16; 16] = std::array::from_fn(|i| 900 + 71 * i as u16 + 13 * k);
        let failsafe = k == 4;
        for u in us {
            text.push_str(&format!("{u},"));
        }
        text.push_str(&format!("16,{}\n", u8::from(failsafe)));
        rows.push((us, failsafe));
    }
    let rc = tmp("rc.csv");
    std::fs::write(&rc, text).unwrap();
    let frames = tmp("frames.csv");
    let (code, _, err) = dart(&[
        "block",
        "sbus_encode",
        "--input",
        rc.to_str().unwrap(),
        "--output",
        frames.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let out = std::fs::read_to_string(&frames).unwrap();
    let mut lines = out.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[..2], ["frame.len", "frame.data"]);
    for ((us, failsafe), line) in rows.iter().zip(lines) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells[0], "25");
        // the 64-byte buffer: the 25 frame bytes, then zeros, two hex digits each
        let hex: String = sbus_frame(us, *failsafe)
            .iter()
            .chain(&[0u8; 39])
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(cells[1], hex, "{line}");
    }
    // read back by the decoder: the channels of the input, exactly
    let decoded = tmp("decoded.csv");
    let (code, _, err) = dart(&[
        "block",
        "sbus_decode",
        "--input",
        frames.to_str().unwrap(),
        "--output",
        decoded.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&decoded).unwrap();
    for ((us, failsafe), line) in rows.iter().zip(text.lines().skip(1)) {
        let cells: Vec<u16> = line
            .split(',')
            .take(18)
            .map(|c| c.parse().unwrap())
            .collect();
        assert_eq!(cells[..16], us[..], "{line}");
        assert_eq!(cells[17], u16::from(*failsafe), "{line}");
    }
    // a byte cell with a wrong length or a non-hex digit is an error naming it
    let bad = tmp("bad-frames.csv");
    std::fs::write(&bad, "frame.len,frame.data\n25,0fzz\n").unwrap();
    let (code, _, err) = dart(&[
        "block",
        "sbus_decode",
        "--input",
        bad.to_str().unwrap(),
        "--output",
        decoded.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains(
            "bad-frames.csv:2: column `frame.data`: 4 hexadecimal digits for 64 bytes, expected 128"
        ),
        "{err}"
    );
}

#[test]
fn block_refuses_missing_and_twice_named_columns_and_reports_nan_rows() {
    let input = tmp("partial.csv");
    let output = tmp("partial-out.csv");
    let run = |text: &str| {
        std::fs::write(&input, text).unwrap();
        dart(&[
            "block",
            "madgwick",
            "--input",
            input.to_str().unwrap(),
            "--output",
            output.to_str().unwrap(),
        ])
    };
    // a missing column was read as 0
    let (code, _, err) =
        run("imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y\n0,0,0,0,0\n");
    assert_eq!(code, 2);
    assert!(
        err.contains("partial.csv:1: input `imu` (ImuSample) lacks columns imu.accel.z (an input is given by all of its columns or none)"),
        "{err}"
    );
    // a column named twice was ignored
    let (code, _, err) = run(
        "imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z,imu.gyro.x\n0,0,0,0,0,-9.8,1\n",
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("column `imu.gyro.x` appears twice (columns 1 and 7)"),
        "{err}"
    );
    // NaN rows were skipped without a word: the block gets them (and counts them in its
    // health output), the run says how many there were
    let mut text =
        String::from("t,imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n");
    for k in 0..10 {
        let gx = if k == 3 || k == 7 { "NaN" } else { "0" };
        text.push_str(&format!("{k},{gx},0,0,0,0,-9.80665\n"));
    }
    let (code, _, err) = run(&text);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains(
            "2 of 10 rows hold NaN or infinite cells (first at line 5, column `imu.gyro.x`)"
        ),
        "{err}"
    );
    assert!(
        err.contains("columns t name no input of `madgwick`; ignored"),
        "{err}"
    );
    // madgwick rejects the NaN samples and counts them (health.counts.0, bad_gyro)
    let out = std::fs::read_to_string(&output).unwrap();
    let last: Vec<&str> = out.lines().last().unwrap().split(',').collect();
    assert_eq!(last[4], "2", "{out}");
    // integers must fit their field: 70000 is no u16 (it was clamped by `as`)
    let mut rc: String = (0..16).map(|i| format!("rc.us.{i},")).collect();
    rc.push_str("rc.count,rc.failsafe\n");
    rc.push_str(&"1500,".repeat(15));
    rc.push_str("70000,16,0\n");
    let big = tmp("rc-big.csv");
    std::fs::write(&big, rc).unwrap();
    let (code, _, err) = dart(&[
        "block",
        "sbus_encode",
        "--input",
        big.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("rc-big.csv:2: column `rc.us.15`: 70000 does not fit u16"),
        "{err}"
    );
}

#[test]
fn sim_flies_the_mission_of_its_graph() {
    // `dart sim dart10_fcf_mf` failed with `--param: no block named planner`: a graph
    // with a `trajectory` block flies the line (chapter 4)
    let (code, line) = common::sim_json(&["dart10_fcf_mf"]);
    assert_eq!(code, 0, "{line}");
    assert_eq!(line["completed"], true);
    assert!(common::json_f64(&line, &["samples"]) > 1000.0, "{line}");
    // --speed goes to that block's `max_speed`: twice the peak speed, a shorter flight
    let (_, fast) = common::sim_json(&["dart10_fcf_mf", "--speed", "0.2"]);
    let (t0, t1) = (
        common::json_f64(&line, &["sim_seconds"]),
        common::json_f64(&fast, &["sim_seconds"]),
    );
    assert!(t1 < t0 - 10.0, "0.1 m/s: {t0} s, 0.2 m/s: {t1} s");
    // the same flight as with --scenario line
    let (_, explicit) = common::sim_json(&["dart10_fcf_mf", "--scenario", "line"]);
    for k in [
        "sigma_truth_cm",
        "sigma_estimate_cm",
        "estimator_rms_error_cm",
        "samples",
    ] {
        assert_eq!(explicit[k], line[k], "{k}");
    }
    // a graph that flies neither mission, a scenario the graph does not fly: said so
    let (code, _, err) = dart(&["sim", "example_hover"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("example_hover has neither a `planner` block (the gate mission of chapter 5) nor a `trajectory` block (the line of chapter 4)"),
        "{err}"
    );
    let (code, _, err) = dart(&[
        "sim",
        "dart10_fcf_mf",
        "--scenario",
        "gates",
        "--speed",
        "1",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--speed sets `planner.speed`, but dart10_fcf_mf has no block `planner` (is --scenario gates right for this graph?)"),
        "{err}"
    );
    let (code, _, err) = dart(&["sim", "dart10_fcf_mf", "--scenario", "gates"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("estimate channel `t265.pose`, the default of --scenario gates, is not an output of the graph"),
        "{err}"
    );
}

#[test]
fn a_run_too_short_for_the_statistics_says_so() {
    // it printed a table of NaN and `-0.000 cm over 0 samples`
    let (code, out, _) = dart(&["sim", "--duration", "3"]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("no tracking statistics yet: 0 samples with a valid estimate from --settle 5 s to the end of the flight (3.0 s)"),
        "{out}"
    );
    assert!(!out.contains("NaN") && !out.contains("-0.000"), "{out}");
    let (code, v) = common::sim_json(&["--duration", "3"]);
    assert_eq!(code, 1);
    assert_eq!(v["samples"], 0);
    assert!(
        v["sigma_truth_cm"]["x"].is_null() && v["estimator_rms_error_cm"].is_null(),
        "{v}"
    );
    assert_eq!(v["completed"], false);
    // a --settle that no run reaches is an error; it answered `"completed": true`
    let (code, _, err) = dart(&["sim", "--settle", "1000"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--settle 1000: the statistics start at --settle seconds, which must be >= 0 and less than --duration 600"),
        "{err}"
    );
}
