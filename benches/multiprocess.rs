//! Lockstep speed of the DART-2 gate mission (`dart2_gates`, seed 3, 47.13 s of
//! logical time to "mission complete") in one process (`dart run --lockstep`) and in
//! four (`dart launch --lockstep`: nav, sim, vision and the recorder `log`, linked by
//! iceoryx2), both recording the same log (docs/multiprocess.md). Each sample is one
//! whole run of the `dart` binary, start-up included; the launcher's own figures
//! (x real time, shared memory) are printed once before the timing.
//!
//! `cargo bench --bench multiprocess -- --quick`

use criterion::{Criterion, criterion_group, criterion_main};
use std::process::Command;
use std::time::Duration;

fn dart(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(args)
        .output()
        .expect("dart runs");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "dart {args:?}:\n{err}");
    err
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let log = dir.path().join("gates.mcap");
    let log = log.to_str().expect("a UTF-8 path");
    let common = [
        "--lockstep",
        "--duration",
        "60",
        "--seed",
        "3",
        "--record",
        log,
    ];
    let mut run = vec!["run", "dart2_gates"];
    run.extend_from_slice(&common);
    let mut launch = vec!["launch", "dart2_gates"];
    launch.extend_from_slice(&common);
    for l in dart(&launch).lines() {
        if l.contains("processes ready") || l.starts_with("stopped at") {
            println!("dart launch: {l}");
        }
    }
    let mut g = c.benchmark_group("gate mission lockstep (47 s logical)");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("one process (dart run)", |b| b.iter(|| dart(&run)));
    g.bench_function("four processes (dart launch)", |b| b.iter(|| dart(&launch)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
