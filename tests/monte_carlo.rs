//! `dart sim --monte-carlo N` (issue 15): each mission is the flight of `dart sim --seed K`,
//! the study does not depend on `--jobs`, its percentiles are those of numpy's default
//! definition over the runs' own figures, missions that fail are counted and named, and
//! bad options are refused with a message naming them.

mod common;

use common::{dart, sim_json};
use serde_json::Value;

/// `dart sim ARGS --monte-carlo N --json`: (exit code, the study).
fn study(n: &str, args: &[&str]) -> (i32, Value) {
    let mut all = vec!["sim", "--monte-carlo", n, "--json"];
    all.extend_from_slice(args);
    let (code, out, err) = dart(&all);
    let v = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    (code, v)
}

/// A summary or study without what depends on the computer (wall time, threads).
fn without_wall(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_seconds");
        o.remove("jobs");
        if let Some(Value::Array(runs)) = o.get_mut("runs") {
            for r in runs {
                if let Some(s) = r.get_mut("summary").and_then(Value::as_object_mut) {
                    s.remove("wall_seconds");
                }
            }
        }
    }
    v
}

/// Linear interpolation between closest ranks (numpy's default), written out again here
/// from its definition: h = (n - 1) p, x[floor h] + frac(h) (x[floor h + 1] - x[floor h]).
fn numpy_percentile(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let h = (v.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn each_mission_is_its_own_dart_sim_run_and_the_figures_are_their_percentiles() {
    // three full gate missions (seeds 4, 5, 6), two at a time
    let (code, s) = study("3", &["--seed", "4", "--jobs", "2"]);
    assert_eq!(code, 0, "{s}");
    assert_eq!(s["missions"], 3);
    assert_eq!(
        (s["first_seed"].clone(), s["last_seed"].clone()),
        (4.into(), 6.into())
    );
    let runs = s["runs"].as_array().unwrap();
    assert_eq!(
        runs.iter()
            .map(|r| r["seed"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [4, 5, 6]
    );
    for (k, r) in (4..).zip(runs) {
        // the summary is what `dart sim --seed K --json` prints, but for the wall time
        let (c, alone) = sim_json(&["--seed", &k.to_string()]);
        assert_eq!(c, 0, "{alone}");
        let mut alone = alone;
        alone.as_object_mut().unwrap().remove("wall_seconds");
        let mut mine = r["summary"].clone();
        mine.as_object_mut().unwrap().remove("wall_seconds");
        assert_eq!(mine, alone, "seed {k}");
        assert_eq!(r["completed"], true);
        assert_eq!(r["end"], "complete");
    }
    // the seeds differ: a study of one seed three times would be no study
    let x: Vec<f64> = runs
        .iter()
        .map(|r| num(&r["summary"]["sigma_truth_cm"]["x"]))
        .collect();
    assert!(x[0] != x[1] && x[1] != x[2], "{x:?}");
    assert_eq!(s["completed"], 3);
    assert_eq!(num(&s["completion_rate"]), 1.0);
    assert_eq!(s["not_completed"], serde_json::json!([]));
    assert_eq!(s["missions_with_statistics"], 3);
    // each figure: the percentiles of the runs' own σ
    let fields: [(&str, Option<&str>); 9] = [
        ("sigma_estimate_cm", Some("x")),
        ("sigma_estimate_cm", Some("y")),
        ("sigma_estimate_cm", Some("z")),
        ("sigma_estimate_yaw_deg", None),
        ("sigma_truth_cm", Some("x")),
        ("sigma_truth_cm", Some("y")),
        ("sigma_truth_cm", Some("z")),
        ("sigma_truth_yaw_deg", None),
        ("estimator_rms_error_cm", None),
    ];
    for (field, axis) in fields {
        let get = |v: &Value| match axis {
            Some(a) => v[field][a].clone(),
            None => v[field].clone(),
        };
        let vals: Vec<f64> = runs.iter().map(|r| num(&get(&r["summary"]))).collect();
        let fig = get(&s);
        for (p, name) in [(0.5, "p50"), (0.95, "p95"), (1.0, "max")] {
            let want = numpy_percentile(vals.clone(), p);
            let got = num(&fig[name]);
            assert!(
                (got - want).abs() <= 1e-12 * want.abs(),
                "{field} {axis:?} {name}: {got} vs {want} of {vals:?}"
            );
        }
        // three values: the median is the middle one
        let mut sorted = vals.clone();
        sorted.sort_by(f64::total_cmp);
        assert_eq!(num(&fig["p50"]), sorted[1], "{field} {axis:?}");
    }
}

#[test]
fn the_study_does_not_depend_on_jobs() {
    // short flights: the study is the same table and the same runs on 1 and on 2 threads
    let args = ["--seed", "11", "--duration", "12"];
    let (c1, one) = study("4", &[&args[..], &["--jobs", "1"]].concat());
    let (c2, two) = study("4", &[&args[..], &["--jobs", "2"]].concat());
    assert_eq!((c1, c2), (1, 1), "12 s is not a mission: none completes");
    assert_eq!(one["jobs"], 1);
    assert_eq!(two["jobs"], 2);
    assert_eq!(without_wall(one.clone()), without_wall(two));
    assert_eq!(one["missions_with_statistics"], 4, "{one}");
    let table = |jobs: &str| {
        let mut a = vec!["sim", "--monte-carlo", "4", "--jobs", jobs];
        a.extend_from_slice(&args);
        let (code, out, err) = dart(&a);
        assert_eq!(code, 1, "{out}{err}");
        assert!(err.contains("4 missions in"), "{err}");
        out
    };
    let t1 = table("1");
    assert_eq!(t1, table("2"));
    assert!(
        t1.starts_with("Monte-Carlo: 4 missions of dart2_gates.ron, seeds 11 to 14\n"),
        "{t1}"
    );
    assert!(t1.contains("completed: 0/4 (0.0 %)"), "{t1}");
    // the table's p50 of truth x is the JSON's, to its three decimals
    let x = &one["sigma_truth_cm"]["x"];
    let row = t1.lines().find(|l| l.starts_with("x horiz. (cm)")).unwrap();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(cols[6], format!("{:.3}", num(&x["p50"])), "{row}");
    assert_eq!(cols[8], format!("{:.3}", num(&x["max"])), "{row}");
    for k in 11..15 {
        assert!(
            t1.contains(&format!(
                "  seed {k}: mission not complete when the run ended at 12.0 s"
            )),
            "{t1}"
        );
    }
}

#[test]
fn missions_that_fail_are_counted_and_named() {
    // the receiver fails safe at 4 s: manual mode, the FC drops the motors; no mission
    // completes, and each seed says what happened
    let (code, s) = study(
        "3",
        &[
            "--seed",
            "7",
            "--fault",
            "rx-failsafe@4",
            "--duration",
            "10",
        ],
    );
    assert_eq!(code, 1, "{s}");
    assert_eq!(s["completed"], 0);
    assert_eq!(num(&s["completion_rate"]), 0.0);
    let failed = s["not_completed"].as_array().unwrap();
    assert_eq!(
        failed
            .iter()
            .map(|f| f["seed"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [7, 8, 9]
    );
    for f in failed {
        let why = f["reason"].as_str().unwrap();
        assert!(
            why.starts_with("mission not complete when the run ended at 10.0 s"),
            "{why}"
        );
        let (_, actions) = why.split_once("; rx-failsafe at 4 s: ").expect(why);
        assert!(actions.contains("pilot failsafe (manual)"), "{why}");
        assert!(why.contains("ground contact at"), "{why}");
    }
    for r in s["runs"].as_array().unwrap() {
        assert_eq!(r["completed"], false);
        assert_eq!(r["summary"]["completed"], false);
        assert_eq!(r["summary"]["faults"][0]["ground_contact"], true, "{r}");
    }
}

#[test]
fn bad_studies_are_refused_with_the_flag_named() {
    let refused = |args: &[&str], says: &str| {
        let mut a = vec!["sim"];
        a.extend_from_slice(args);
        let (code, out, err) = dart(&a);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(out.is_empty(), "{args:?}: {out}");
    };
    refused(
        &["--monte-carlo", "0"],
        "--monte-carlo 0: a study needs at least one mission",
    );
    refused(
        &["--monte-carlo", "1000000000"],
        "--monte-carlo 1000000000: at most 100000 missions",
    );
    refused(&["--monte-carlo", "-3"], "unexpected argument '-3'");
    refused(
        &["--monte-carlo", "many"],
        "invalid value 'many' for '--monte-carlo <N>'",
    );
    refused(
        &["--monte-carlo", "2", "--seed", "18446744073709551615"],
        "would be past the largest seed, 18446744073709551615",
    );
    refused(&["--monte-carlo", "2", "--jobs", "0"], "--jobs 0");
    refused(
        &["--monte-carlo", "2", "--jobs", "100000"],
        "--jobs 100000: at most 256",
    );
    refused(
        &["--jobs", "2"],
        "required arguments were not provided:\n  --monte-carlo <N>",
    );
    let log = common::tmp("monte_carlo", "study.mcap");
    let dir = common::tmp("monte_carlo", "report");
    let _ = std::fs::remove_dir_all(&dir);
    for (flag, extra) in [
        ("--record", Some(log.to_str().unwrap())),
        ("--report", Some(dir.to_str().unwrap())),
        ("--realtime", None),
        ("--foxglove", None),
        ("--video", Some("study.avi")),
        ("--windows", None),
        ("--compare", Some("dart2_gates")),
    ] {
        let mut a = vec!["--monte-carlo", "2", flag];
        a.extend(extra);
        refused(&a, &format!("--monte-carlo cannot be used with {flag}: "));
    }
    // refused before anything was written
    assert!(!log.exists() && !dir.exists());
    // a bad option of the missions themselves stops the study with dart sim's message
    refused(
        &["--monte-carlo", "3", "--speed=-1"],
        "--speed -1: must be positive",
    );
    refused(
        &["--monte-carlo", "3", "no_such_graph"],
        "cannot read `no_such_graph`",
    );
}
