//! Lockstep speed of the DART-2 gate mission (`dart2_gates`, seed 3, 47.13 s of
//! logical time to "mission complete") in one process (`dart run --lockstep`) and in
//! four (`dart launch --lockstep`: nav, sim, vision and the recorder `log`, linked by
//! iceoryx2), both recording the same log (docs/multiprocess.md). Each criterion sample
//! is one whole run of the `dart` binary, start-up included.
//!
//! Before the timing, a summary: the launcher's own figures (logical seconds per wall
//! second between `Start` and the last `Done`, start-up excluded; the shared memory of
//! the run) for the gate mission and for the rendered gate mission (660x660 frames cross
//! from the renderer to the detector), against the targets (4-process lockstep at least
//! 200x real time; shared memory at most 64 MB, Docker's default /dev/shm).
//!
//! `cargo bench --bench multiprocess -- --quick`

use criterion::{Criterion, criterion_group, criterion_main};
use std::process::Command;
use std::time::{Duration, Instant};

fn dart(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(args)
        .output()
        .expect("dart runs");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "dart {args:?}:\n{err}");
    err
}

/// The number before `x real time` in the launcher's last line.
fn speed(out: &str) -> f64 {
    out.lines()
        .rev()
        .find_map(|l| {
            let (head, _) = l.split_once("x real time")?;
            head.rsplit(['(', ' ']).next()?.parse().ok()
        })
        .unwrap_or(f64::NAN)
}

/// Reserved MB of shared memory from `... shared memory N files, R MB reserved, ...`.
fn shm_mb(out: &str) -> f64 {
    out.lines()
        .find_map(|l| {
            let (head, _) = l.split_once(" MB reserved")?;
            head.rsplit(' ').next()?.parse().ok()
        })
        .unwrap_or(f64::NAN)
}

fn args<'a>(cmd: &'a str, graph: &'a str, log: &'a str) -> Vec<&'a str> {
    vec![
        cmd,
        graph,
        "--lockstep",
        "--duration",
        "60",
        "--seed",
        "3",
        "--record",
        log,
    ]
}

/// The LET latency from a camera frame's arrival (the camera's publication, release +
/// deadline) to the command leaving the communication block (its publication) along
/// `chain` (block names, the camera first): a stage released at `r` reads the latest
/// sample stamped `<= r` (docs/time.md), so the first release of the next stage that
/// sees a sample stamped `s` is `ceil(s / p) p`, and its output is stamped that plus its
/// deadline. Over every camera release of 10 s: (min, p50, max) seconds. It is the same in
/// one process and across processes (placement changes no stamp; in real time a sample
/// not there at its stamp is a LET violation, which the verdict reports), and it is the
/// delay a latency filter compensates (plus the camera's own capture latency).
fn chain_latency(graph: &str, chain: &[&str]) -> (f64, f64, f64) {
    let g = dart::load::load_runnable(graph, &[]).expect("graph");
    let w = dart_framework::exec::Wiring::new(&g);
    let stage = |name: &str| {
        let b = g
            .block(name)
            .unwrap_or_else(|| panic!("{graph} has no block {name}"));
        let c = w
            .channels
            .iter()
            .find(|c| c.block == b)
            .unwrap_or_else(|| panic!("{name} has no output"));
        (c.period, c.deadline)
    };
    let stages: Vec<(u64, u64)> = chain.iter().map(|n| stage(n)).collect();
    let hz = g.time.base_hz;
    let (p_cam, d_cam) = stages[0];
    let mut all: Vec<u64> = (0..10 * hz / p_cam)
        .map(|k| {
            let arrival = k * p_cam + d_cam;
            let mut s = arrival;
            for &(p, d) in &stages[1..] {
                s = s.div_ceil(p) * p + d;
            }
            s - arrival
        })
        .collect();
    all.sort_unstable();
    let sec = |t: u64| t as f64 / hz as f64;
    (
        sec(all[0]),
        sec(all[all.len() / 2]),
        sec(all[all.len() - 1]),
    )
}

fn bench(c: &mut Criterion) {
    for (graph, chain) in [
        ("dart2_gates", &["camera", "planner", "control", "comm"][..]),
        (
            "dart12_scf_mf_3dof",
            &["camera", "estimator", "control", "comm"][..],
        ),
    ] {
        let (lo, p50, hi) = chain_latency(graph, chain);
        println!(
            "{graph}: frame arrival -> command leaving `comm` ({}): min {:.1} ms, p50 {:.1} ms, \
             max {:.1} ms (LET: one process = four processes)",
            chain.join(" -> "),
            lo * 1e3,
            p50 * 1e3,
            hi * 1e3
        );
    }
    let dir = tempfile::tempdir().expect("a temporary directory");
    let log = dir.path().join("gates.mcap");
    let log = log.to_str().expect("a UTF-8 path");
    println!("lockstep, seed 3, recording; the launcher's figures (start-up excluded):");
    for graph in ["dart2_gates", "dart2_gates_rendered"] {
        let t = Instant::now();
        let single = dart(&args("run", graph, log));
        let single_wall = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let multi = dart(&args("launch", graph, log));
        let multi_wall = t.elapsed().as_secs_f64();
        for l in multi.lines() {
            if l.contains("processes ready") || l.starts_with("stopped at") {
                println!("  dart launch {graph}: {l}");
            }
        }
        let x = speed(&multi);
        let mb = shm_mb(&multi);
        println!(
            "  {graph}: 4 processes {x:.0}x real time (target >= 200x: {}), whole runs {multi_wall:.2} s \
             against {single_wall:.2} s in one process (`dart run`: {}); shared memory {mb:.2} MB \
             reserved (target <= 64 MB: {})",
            if x >= 200.0 { "met" } else { "MISSED" },
            single
                .lines()
                .rev()
                .find(|l| l.starts_with("stopped at") || l.starts_with("ran "))
                .unwrap_or("?")
                .trim(),
            if mb <= 64.0 { "met" } else { "MISSED" },
        );
    }
    let run = args("run", "dart2_gates", log);
    let launch = args("launch", "dart2_gates", log);
    let mut g = c.benchmark_group("gate mission lockstep (47 s logical)");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("one process (dart run)", |b| b.iter(|| dart(&run)));
    g.bench_function("four processes (dart launch)", |b| b.iter(|| dart(&launch)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
