//! The real-time executor reproduces lockstep: a real-time run is recorded and replayed
//! by the lockstep replay, bit for bit. Runs are short (about 1 s). On a loaded machine
//! deadlines are missed; the executor detects every read that a miss affects (a LET
//! violation), and the equality is asserted for every run that reports none, deadline
//! misses or not (so the detection itself is tested); a run with a violation is
//! retried once, then the test says so and does not assert.

mod common;
use common::*;
use dart_framework::block::BuildContext;
use dart_framework::exec::{RtConfig, RtExecutor, RtReport, RunEnd, Runtime};
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::Scalar;
use dart_framework::param::ParamError;
use dart_framework::record::{Log, McapRecorder, replay};
use dart_framework::{Block, BlockSpec, Context, Graph, In, Io, Out, Params, RateSpec, Registry};
use std::io::Cursor;

const X: In<Scalar> = In::new(0, "x", "in").required();
const Y: Out<Scalar> = Out::new(0, "y", "out");

/// `sleeper`: copies x to y after sleeping 20 ms (a block that overruns its deadline;
/// a test fixture, not a pure block).
const SLEEPER: BlockSpec = BlockSpec {
    kind: "sleeper",
    doc: "test: overruns",
    inputs: &[X.spec()],
    outputs: &[Y.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    build: build_sleeper,
    portable: true,
};
fn build_sleeper(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(Sleeper))
}
struct Sleeper;
impl Block for Sleeper {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        std::thread::sleep(std::time::Duration::from_millis(20));
        let v = io.read(X).copied().unwrap_or_default();
        io.write(Y, v);
    }
}

/// `inplace`: adds its input to its output slot in place (`Io::output_mut`), so its
/// result depends on what the executor leaves in the pending slot between releases.
const INPLACE: BlockSpec = BlockSpec {
    kind: "inplace",
    doc: "test: y += x in place",
    inputs: &[X.spec()],
    outputs: &[Y.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    build: |_, _| Ok(Box::new(InPlace)),
    portable: true,
};
struct InPlace;
impl Block for InPlace {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let x = io.read(X).map_or(1.0, |s| s.value);
        if let Some(y) = io.output_mut(Y) {
            y.value = y.value * 0.5 + x;
        }
    }
}

/// The tests' real-time runs take turns: eight runs at once on a 2-core machine would
/// make each other miss their deadlines.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn reg() -> Registry {
    Registry::build(&[SPECS, &[SLEEPER, INPLACE]]).expect("test specs are consistent")
}

fn load_g(text: &str) -> Graph {
    let src = MemSource {
        files: vec![("g.ron".into(), text.into())],
    };
    graph::load_checked(&src, "g.ron", &reg(), &[]).unwrap()
}

/// Every thesis rate, a cycle, a short deadline, a 20 Hz reader of a 200 Hz wire.
const GRAPH: &str = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200, params: (noise: 1.0)),
        "fast": (kind: "gain", rate: 200, params: (k: 0.5)),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0)),
        "mid": (kind: "gain", rate: 44, deadline: 0.005, params: (k: -1.0)),
        "p22": (kind: "probe", rate: 22),
        "p20": (kind: "probe", rate: 20),
    },
    wires: [
        "src.y -> fast.x", "fast.y -> fast.fb",
        "fast.y -> amp.x", "amp.y -> mid.x", "src.y -> mid.fb",
        "mid.y -> p22.x", "src.y -> p20.x",
    ],
)"#;

fn cfg() -> RtConfig {
    RtConfig {
        priority: Some(20),
        ..RtConfig::default()
    }
}

/// Runs `text` in real time for `seconds`, recording every wire to memory.
fn record_rt(text: &str, seed: u64, seconds: f64, cfg: RtConfig) -> (RtReport, Vec<u8>) {
    let g = load_g(text);
    let end = g.time.ticks(seconds).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &g, seed, &[]).unwrap();
    let mut ex = RtExecutor::new(g, seed, cfg).unwrap();
    let report = ex.run(end, Some(&mut rec));
    let bytes = rec.finish(&report.end).unwrap().unwrap().into_inner();
    (report, bytes)
}

/// Runs, retrying once if the machine was so loaded that a read was affected (a LET
/// violation reported). A run with deadline misses but no affected read must still
/// replay exactly: that checks the executor's detection, not just its happy path.
fn reproducible_run(text: &str, seed: u64, seconds: f64) -> Option<(RtReport, Vec<u8>)> {
    for attempt in 0..2 {
        let (report, bytes) = record_rt(text, seed, seconds, cfg());
        if report.outputs_exact() && report.queue_lost == 0 {
            return Some((report, bytes));
        }
        eprintln!(
            "attempt {attempt}: not reproducible, retrying\n{}",
            report.summary()
        );
    }
    None
}

#[test]
fn real_time_run_replays_bit_identically_in_lockstep() {
    let _turn = serial();
    let Some((report, bytes)) = reproducible_run(GRAPH, 11, 1.0) else {
        eprintln!("machine too loaded: every attempt missed a deadline; equality not asserted");
        return;
    };
    assert_eq!(report.end, RunEnd::Duration { tick: 6600 });
    assert_eq!(report.threads.len(), 5, "one thread per rate class");
    let src = report.blocks.iter().find(|b| b.name == "src").unwrap();
    assert_eq!(src.releases, 200, "releases at ticks 0, 33, ... < 6600");
    let log = Log::parse(&bytes).unwrap();
    let r = replay(&log, &reg(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    // every publication of the non-source blocks before tick 6600 was compared:
    // fast 199 (pub 33..6567), amp 29, mid 44 (deadline 33 ticks), p22 2 x 21, p20 2 x 19
    assert_eq!(r.compared, 199 + 29 + 44 + 42 + 38);
    assert_eq!(r.fed, 199, "the counter's samples are fed back");
    assert_eq!(report.observed, log.messages.len() as u64);
}

#[test]
fn real_time_and_lockstep_logs_are_identical() {
    let _turn = serial();
    // the counter has no noise: the whole log, sources included, is a function of the
    // graph, so the lockstep recording and the real-time recording are the same bytes
    let text = GRAPH.replace("noise: 1.0", "noise: 0.0");
    let Some((_, rt_bytes)) = reproducible_run(&text, 3, 0.6) else {
        return;
    };
    let g = load_g(&text);
    let end = g.time.ticks(0.6).unwrap();
    let mut ls = Runtime::new(g, 3).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &ls.graph, 3, &[]).unwrap();
    let e = ls.run_until(end, &mut rec);
    let ls_bytes = rec.finish(&e).unwrap().unwrap().into_inner();
    let msgs = |b: &[u8]| {
        let l = Log::parse(b).unwrap();
        (
            l.end_tick,
            l.messages
                .into_iter()
                .map(|m| (m.topic, m.tick, m.bytes))
                .collect::<Vec<_>>(),
        )
    };
    assert_eq!(msgs(&rt_bytes), msgs(&ls_bytes));
}

#[test]
fn in_place_outputs_match_lockstep_slot_reuse() {
    let _turn = serial();
    // lockstep swaps pending and published slots: an in-place writer sees the value it
    // wrote two publications earlier; the real-time executor must leave the same there
    let text = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200, params: (noise: 1.0)),
        "acc": (kind: "inplace", rate: 200),
        "acc30": (kind: "inplace", rate: 30),
    },
    wires: ["src.y -> acc.x", "acc.y -> acc30.x"],
)"#;
    let Some((_, bytes)) = reproducible_run(text, 9, 0.7) else {
        return;
    };
    let log = Log::parse(&bytes).unwrap();
    let r = replay(&log, &reg(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    assert!(r.compared > 100);
}

#[test]
fn a_stop_request_ends_at_the_same_tick_as_lockstep() {
    let _turn = serial();
    let text = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200, params: (noise: 1.0)),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0)),
        "stop": (kind: "stop_after", rate: 20, params: (n: 10)),
    },
    wires: ["src.y -> amp.x"],
)"#;
    let Some((report, bytes)) = reproducible_run(text, 5, 5.0) else {
        return;
    };
    // base 600 Hz (200, 30, 20 Hz): release 10 of the 20 Hz block is at tick 10 * 30 = 300
    // (0.5 s), long before 5 s
    assert_eq!(
        report.end,
        RunEnd::Stopped {
            tick: 300,
            reason: "done".into()
        }
    );
    let log = Log::parse(&bytes).unwrap();
    assert!(log.stopped);
    assert_eq!(log.end_tick, 300);
    let r = replay(&log, &reg(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    assert!(r.compared > 10);
}

#[test]
fn a_driver_fed_source_replays_bit_identically() {
    let _turn = serial();
    // the counter is replaced by a driver thread publishing at irregular times
    let text = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "amp": (kind: "gain", rate: 200, params: (k: 3.0)),
        "p": (kind: "probe", rate: 30),
    },
    wires: ["src.y -> amp.x", "amp.y -> p.x"],
)"#;
    for attempt in 0..2 {
        let g = load_g(text);
        let end = g.time.ticks(0.8).unwrap();
        let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &g, 1, &[]).unwrap();
        let mut ex = RtExecutor::new(g, 1, cfg()).unwrap();
        let mut src = ex.source("src").unwrap();
        assert!(ex.source("amp").is_err(), "only blocks without inputs");
        let stop = ex.stop_handle();
        let driver = std::thread::spawn(move || {
            let mut stamps = Vec::new();
            let mut i = 0u32;
            // the run starts 50 ms after `run`; publish until it is over
            let t0 = std::time::Instant::now();
            while t0.elapsed().as_secs_f64() < 1.2 {
                if let Some(t) = src.publish(
                    0,
                    Scalar {
                        value: f64::from(i),
                    },
                ) {
                    stamps.push(t);
                    i += 1;
                }
                std::thread::sleep(std::time::Duration::from_micros(
                    1500 + 700 * u64::from(i % 5),
                ));
            }
            stamps
        });
        let report = ex.run(end, Some(&mut rec));
        let stamps = driver.join().unwrap();
        drop(stop);
        let bytes = rec.finish(&report.end).unwrap().unwrap().into_inner();
        assert!(stamps.windows(2).all(|w| w[0] < w[1]), "stamps increase");
        if !report.outputs_exact() {
            eprintln!("attempt {attempt}: reads affected\n{}", report.summary());
            continue;
        }
        let log = Log::parse(&bytes).unwrap();
        let r = replay(&log, &reg(), &[], &[]).unwrap();
        assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
        assert!(r.fed > 20, "driver samples recorded: {}", r.fed);
        assert!(r.compared > 20);
        return;
    }
}

#[test]
fn interrupt_ends_the_run_and_the_log_replays() {
    let _turn = serial();
    let g = load_g(GRAPH);
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &g, 2, &[]).unwrap();
    let mut ex = RtExecutor::new(g, 2, cfg()).unwrap();
    let h = ex.stop_handle();
    let t = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(400));
        h.interrupt();
    });
    let report = ex.run(u64::MAX / 4, Some(&mut rec));
    t.join().unwrap();
    assert!(report.interrupted);
    let RunEnd::Stopped { tick, reason } = &report.end else {
        panic!("{:?}", report.end)
    };
    assert_eq!(reason, "interrupted");
    // 400 ms after the call, minus the 50 ms lead: about 0.35 s = 2310 ticks
    assert!((1000..66_000).contains(tick), "tick {tick}");
    let bytes = rec.finish(&report.end).unwrap().unwrap().into_inner();
    if report.outputs_exact() {
        let log = Log::parse(&bytes).unwrap();
        let r = replay(&log, &reg(), &[], &[]).unwrap();
        assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    }
}

#[test]
fn an_overrun_is_detected_and_marks_the_run_not_reproducible() {
    let _turn = serial();
    let text = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "slow": (kind: "sleeper", rate: 200),
        "p": (kind: "probe", rate: 100),
    },
    wires: ["src.y -> slow.x", "slow.y -> p.x"],
)"#;
    let cfg = RtConfig {
        priority: None,
        ..RtConfig::default()
    };
    let (report, _) = record_rt(text, 0, 0.3, cfg);
    let slow = report.blocks.iter().find(|b| b.name == "slow").unwrap();
    assert!(slow.deadline_misses > 0);
    assert_eq!(
        slow.first_miss,
        Some(0),
        "the first release already overruns"
    );
    assert!(slow.exec.min >= 20_000_000, "exec min {} ns", slow.exec.min);
    assert!(!report.reproducible());
    // the 100 Hz probe (its own thread) reads `slow`, which completes one release per
    // 20 ms while one is due every 5 ms: it falls behind without bound, and the probe's
    // reads of publications not yet written are detected
    assert!(report.let_violations > 0);
    assert!(report.first_violation.is_some());
    assert!(!report.outputs_exact());
    assert!(report.summary().contains("NOT REPRODUCIBLE"));
}

#[test]
fn bad_configuration_is_an_error_not_a_panic() {
    let _turn = serial();
    let g = load_g(GRAPH);
    let bad = |c: RtConfig| {
        RtExecutor::new(g.clone(), 0, c)
            .err()
            .map(|e| e.to_string())
    };
    let e = bad(RtConfig {
        priority: Some(0),
        ..RtConfig::default()
    });
    assert!(e.unwrap().contains("1..=99"));
    let e = bad(RtConfig {
        cpu: Some(100_000),
        ..RtConfig::default()
    });
    assert!(e.unwrap().contains("CPU 100000"));
}
