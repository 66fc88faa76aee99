//! Logical-execution-time visibility (DESIGN.md §2 "Semantics") over a whole 0.5 s
//! hyperperiod of the thesis's rates (base tick 6600 Hz).

mod common;
use common::*;
use dart_framework::Tick;
use dart_framework::exec::{Observer, Runtime};
use dart_framework::msg::{AnySlot, Scalar, Slot};

/// Collects (publication tick, value) of one channel.
struct Tap {
    ch: usize,
    seen: Vec<(Tick, f64)>,
}
impl Observer for Tap {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        if ch == self.ch {
            let v = slot
                .as_any()
                .downcast_ref::<Slot<Scalar>>()
                .unwrap()
                .value
                .value;
            self.seen.push((tick, v));
        }
    }
}

/// A graph with every thesis rate, so the base tick is 6600 Hz.
fn graph(src_rate: u32, probe_rate: u32, src_deadline: Option<&str>) -> String {
    let dl = src_deadline
        .map(|d| format!(", deadline: {d}"))
        .unwrap_or_default();
    format!(
        r#"(
    blocks: {{
        "src": (kind: "counter", rate: {src_rate}{dl}),
        "p": (kind: "probe", rate: {probe_rate}),
        "r44": (kind: "counter", rate: 44),
        "r22": (kind: "counter", rate: 22),
        "r20": (kind: "counter", rate: 20),
    }},
    wires: ["src.y -> p.x"],
)"#
    )
}

/// Value read by each release of the probe, in release order (-1 = nothing yet).
fn probe_reads(text: &str, seconds: f64) -> (u64, Vec<f64>) {
    let g = load(&[("g.ron", text)]).unwrap();
    let base = g.time.base_hz;
    let end = g.time.ticks(seconds).unwrap();
    let mut rt = Runtime::new(g, 1).unwrap();
    let mut tap = Tap {
        ch: rt.channel("p.y").unwrap(),
        seen: vec![],
    };
    rt.run_until(end + 1, &mut tap);
    (base, tap.seen.iter().map(|(_, v)| *v).collect())
}

#[test]
fn thirty_hz_reads_of_a_200_hz_producer_over_a_hyperperiod() {
    let (base, reads) = probe_reads(&graph(200, 30, None), 0.5 + 1.0 / 30.0);
    assert_eq!(base, 6600);
    // release k at tick 220k sees sample j published at 33j + 33 <= 220k.
    let pinned = [
        -1.0, 5.0, 12.0, 19.0, 25.0, 32.0, 39.0, 45.0, 52.0, 59.0, 65.0, 72.0, 79.0, 85.0, 92.0,
        99.0,
    ];
    assert_eq!(&reads[..16], &pinned);
    // k = 3 (tick 660) sees j = 19, published exactly at 660: same-tick visibility.
    for (k, v) in reads.iter().enumerate() {
        let t = 220 * k as i64;
        let expect = if t >= 33 { (t / 33 - 1) as f64 } else { -1.0 };
        assert_eq!(*v, expect, "release {k}");
    }
}

#[test]
fn two_hundred_hz_reads_of_a_30_hz_producer_over_a_hyperperiod() {
    let (_, reads) = probe_reads(&graph(30, 200, None), 0.5);
    assert_eq!(reads.len(), 100);
    for (k, v) in reads.iter().enumerate() {
        let t = 33 * k as i64;
        let expect = if t >= 220 { (t / 220 - 1) as f64 } else { -1.0 };
        assert_eq!(*v, expect, "release {k}");
    }
    // ticks 594, 627, 660, 693: sample 2 (published at 3 * 220 = 660) appears exactly at 660
    assert_eq!(
        &reads[..8],
        &[-1.0; 7].iter().chain(&[0.0]).copied().collect::<Vec<_>>()[..]
    );
    assert_eq!(&reads[18..22], &[1.0, 1.0, 2.0, 2.0]);
}

#[test]
fn shorter_deadline_publishes_earlier() {
    // deadline one base tick: sample j is published at 33j + 1
    let d = format!("{}", 1.0 / 6600.0);
    let (_, reads) = probe_reads(&graph(200, 30, Some(&d)), 0.5);
    for (k, v) in reads.iter().enumerate() {
        let t = 220 * k as i64;
        let expect = if t >= 1 { ((t - 1) / 33) as f64 } else { -1.0 };
        assert_eq!(*v, expect, "release {k}");
    }
}

#[test]
fn outputs_publish_at_release_plus_deadline() {
    let g = load(&[("g.ron", &graph(200, 30, None))]).unwrap();
    let mut rt = Runtime::new(g, 1).unwrap();
    let mut tap = Tap {
        ch: rt.channel("p.y").unwrap(),
        seen: vec![],
    };
    rt.run_until(1000, &mut tap);
    let ticks: Vec<Tick> = tap.seen.iter().map(|(t, _)| *t).collect();
    assert_eq!(ticks, [220, 440, 660, 880]);
}

#[test]
fn cycles_are_legal_and_deterministic() {
    let text = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200),
        "g": (kind: "gain", rate: 200, params: (k: 1.0)),
    },
    wires: ["src.y -> g.x", "g.y -> g.fb"],
)"#;
    let g = load(&[("g.ron", text)]).unwrap();
    let mut rt = Runtime::new(g, 0).unwrap();
    let mut tap = Tap {
        ch: rt.channel("g.y").unwrap(),
        seen: vec![],
    };
    rt.run_until(200, &mut tap);
    // y_k = x_k + 0.5 y_{k-1}, where x_k = k - 1 (the sample of the previous release)
    // and y_{k-1} is g's own output of the previous release.
    let mut y = 0.0;
    let mut expect = vec![];
    for k in 0..tap.seen.len() {
        let x = if k == 0 { 0.0 } else { (k - 1) as f64 };
        y = x + if k == 0 { 0.0 } else { 0.5 * y };
        expect.push(y);
    }
    let got: Vec<f64> = tap.seen.iter().map(|(_, v)| *v).collect();
    assert_eq!(got, expect);
}

#[test]
fn stop_request_ends_the_run_at_that_tick() {
    let text = r#"(blocks: { "s": (kind: "stop_after", rate: 20, params: (n: 3)) })"#;
    let g = load(&[("g.ron", text)]).unwrap();
    let mut rt = Runtime::new(g, 0).unwrap();
    let end = rt.run_until(1_000_000, &mut ());
    assert_eq!(
        end,
        dart_framework::exec::RunEnd::Stopped {
            tick: 3,
            reason: "done".into()
        }
    );
}
