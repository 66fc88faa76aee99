//! Real-time executor (issue 5): release jitter of a 200 Hz block under the real-time
//! executor (absolute `clock_nanosleep` releases, SCHED_FIFO) against a naive
//! `thread::sleep(period)` loop in the same run, printed as a table (p50 / p99 / max of
//! actual minus ideal release time, ~3 s each); then criterion figures of the LET ring's
//! hot path (publish, pin + unpin).
//!
//! `cargo bench --bench realtime -- --quick`

use criterion::Criterion;
use dart_framework::exec::let_ring::{LetRing, Pick};
use dart_framework::exec::stats::Histogram;
use dart_framework::exec::{RtConfig, RtExecutor};
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{Scalar, Slot};
use std::hint::black_box;
use std::time::{Duration, Instant};

const SECONDS: f64 = 3.0;

fn us(v: u64) -> f64 {
    v as f64 / 1e3
}

fn row(name: &str, h: &Histogram) {
    println!(
        "{name:<44} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
        h.count,
        us(h.quantile(0.5).unwrap_or(0)),
        us(h.quantile(0.9).unwrap_or(0)),
        us(h.quantile(0.99).unwrap_or(0)),
        us(h.max)
    );
}

fn executor_jitter(priority: Option<i32>) -> Histogram {
    let text = r#"(blocks: { "b": (kind: "hover", rate: 200) })"#;
    let src = MemSource {
        files: vec![("g.ron".into(), text.into())],
    };
    let reg = dart::registry().expect("registry");
    let g = graph::load_checked(&src, "g.ron", &reg, &[]).expect("graph");
    let end = g.time.ticks(SECONDS).expect("duration");
    let cfg = RtConfig {
        priority,
        ..RtConfig::default()
    };
    let mut ex = RtExecutor::new(g, 0, cfg).expect("executor");
    for w in ex.warnings() {
        println!("warning: {w}");
    }
    let r = ex.run(end, None);
    r.blocks[0].jitter.clone()
}

/// The naive loop: sleep one period after each step; "jitter" is the actual release
/// minus the ideal k * period (so it includes the drift the relative sleep accumulates),
/// `period error` is the interval minus the period.
fn naive(fifo: bool) -> (Histogram, Histogram) {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        if fifo {
            let p = libc::sched_param { sched_priority: 50 };
            // SAFETY: valid pointer, the calling thread.
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
        }
        let period = Duration::from_millis(5);
        let n = (SECONDS * 200.0) as u32;
        let (mut jit, mut per) = (Histogram::default(), Histogram::default());
        let t0 = Instant::now();
        let mut prev = t0;
        for k in 0..n {
            let now = Instant::now();
            let ideal = t0 + period * k;
            jit.record(now.saturating_duration_since(ideal).as_nanos() as u64);
            if k > 0 {
                let d = (now - prev).as_nanos() as i128 - period.as_nanos() as i128;
                per.record(d.unsigned_abs() as u64);
            }
            prev = now;
            black_box(k);
            std::thread::sleep(period);
        }
        let _ = tx.send((jit, per));
    });
    rx.recv().expect("naive loop")
}

fn jitter_table() {
    println!("\nrelease jitter of a 200 Hz block, {SECONDS} s each (actual - ideal release, us)");
    println!(
        "{:<44} {:>8} {:>10} {:>10} {:>10} {:>10}",
        "loop", "releases", "p50", "p90", "p99", "max"
    );
    row(
        "executor, SCHED_FIFO 50, clock_nanosleep abs",
        &executor_jitter(Some(50)),
    );
    row("executor, normal scheduling", &executor_jitter(None));
    let (j, p) = naive(true);
    row("naive thread::sleep(period), SCHED_FIFO 50", &j);
    row("  (its period error |interval - period|)", &p);
    let (j, p) = naive(false);
    row("naive thread::sleep(period), normal", &j);
    row("  (its period error |interval - period|)", &p);
    println!();
}

fn ring_benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("realtime");
    let ring = LetRing::new(13, Slot::<Scalar>::boxed);
    let v = Slot {
        value: Scalar { value: 1.0 },
        tick: None,
    };
    let mut t = 0u64;
    g.bench_function("ring/publish", |b| {
        b.iter(|| {
            t += 33;
            black_box(ring.publish(t, &v))
        })
    });
    let r = t;
    g.bench_function("ring/pin_get_unpin_13_slots", |b| {
        b.iter(|| {
            if let Pick::Found(p) = ring.pin(black_box(r)) {
                black_box(p.slot().tick());
            }
        })
    });
    g.finish();
}

fn main() {
    jitter_table();
    let mut c = Criterion::default().configure_from_args();
    ring_benches(&mut c);
    c.final_summary();
}
