//! Replay on another platform (docs/determinism.md): a log records the platform it ran
//! on; a block whose spec says `portable: false` is compared only on the same platform,
//! and elsewhere its recorded outputs are fed instead of re-executing it.
//!
//! A non-portable block that computes other bits on another machine is modelled by a
//! parameter override at replay (`amp.k`): on the recording platform the replay reports
//! the divergence, on another one it feeds the recorded outputs and everything
//! downstream still matches bit for bit.

mod common;
use common::*;
use dart_framework::exec::Runtime;
use dart_framework::graph::{self, Override};
use dart_framework::record::{Log, McapRecorder, NotPortable, Platform, replay_on};
use dart_framework::{BlockSpec, Registry};
use std::io::Cursor;

/// `gain`, declared not portable (as if it ran third-party C code).
const C_GAIN: BlockSpec = BlockSpec {
    kind: "c_gain",
    portable: false,
    ..GAIN
};

fn reg() -> Registry {
    Registry::build(&[&[COUNTER, PROBE, GAIN, STOP_AFTER, C_GAIN]]).unwrap()
}

const GRAPH: &str = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200, params: (noise: 1.0)),
        "amp": (kind: "c_gain", rate: 30, params: (k: 2.0)),
        "twice": (kind: "gain", rate: 30, params: (k: 2.0)),
        "p": (kind: "probe", rate: 22),
    },
    wires: ["src.y -> amp.x", "amp.y -> twice.x", "twice.y -> p.x"],
)"#;

/// The drone: another architecture, other CPU features, another OpenCV.
fn drone() -> Platform {
    let mut p = Platform::current().with("opencv", "4.5.1");
    p.arch = "aarch64".into();
    p.cpu_features = vec!["neon".into(), "fp16".into()];
    p
}

fn here() -> Platform {
    Platform::current().with("opencv", "4.6.0")
}

fn record(platform: Platform, wires: &[String]) -> Log {
    let src = mem(&[("g.ron", GRAPH)]);
    let g = graph::load_checked(&src, "g.ron", &reg(), &[]).unwrap();
    let end = g.time.ticks(2.0).unwrap();
    let mut rt = Runtime::new(g, 4).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &rt.graph, 4, wires).unwrap();
    rec.set_platform(platform);
    let e = rt.run_until(end, &mut rec);
    let bytes = rec.finish(&e).unwrap().unwrap().into_inner();
    Log::parse(&bytes).unwrap()
}

fn k(v: &str) -> Vec<Override> {
    vec![format!("amp.k={v}").parse().unwrap()]
}

#[test]
fn the_log_records_its_platform() {
    let log = record(drone(), &[]);
    assert_eq!(log.platform, Some(drone()));
}

#[test]
fn on_the_recording_platform_a_non_portable_block_is_compared() {
    let log = record(here(), &[]);
    let r = replay_on(&log, &reg(), &[], &[], &here()).unwrap();
    assert!(r.divergence.is_none());
    assert!(r.platform_differences.is_empty());
    assert!(r.not_portable.is_empty());
    // other bits from the block: reported at its output
    let r = replay_on(&log, &reg(), &k("2.5"), &[], &here()).unwrap();
    let d = r.divergence.expect("amp computes other bits");
    assert_eq!((d.block.as_str(), d.port.as_str()), ("amp", "y"));
}

#[test]
fn on_another_platform_its_recorded_outputs_are_fed_and_the_rest_compared() {
    let log = record(drone(), &[]);
    let same = replay_on(&log, &reg(), &[], &[], &drone()).unwrap();
    // the block would compute other bits here: no false divergence
    let r = replay_on(&log, &reg(), &k("2.5"), &[], &here()).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    assert_eq!(
        r.not_portable,
        vec![NotPortable {
            block: "amp".into(),
            kind: "c_gain".into(),
            fed: true
        }]
    );
    assert_eq!(
        r.platform_differences.len(),
        3,
        "{:?}",
        r.platform_differences
    );
    assert!(r.platform_differences[0].starts_with("architecture aarch64 (here "));
    // amp's publications moved from compared to fed; twice and p still compared
    let amp = log
        .messages
        .iter()
        .filter(|m| log.topics[m.topic] == "amp.y")
        .count() as u64;
    assert!(amp > 50);
    assert_eq!(r.fed, same.fed + amp);
    assert_eq!(r.compared + amp, same.compared);
    // the portable block downstream is still checked: changing it diverges
    let o: Vec<Override> = vec!["twice.k=3.0".parse().unwrap()];
    let r = replay_on(&log, &reg(), &o, &[], &here()).unwrap();
    assert_eq!(r.divergence.expect("twice is portable").block, "twice");
}

#[test]
fn a_non_portable_block_whose_outputs_were_not_recorded_runs_and_is_compared() {
    let log = record(drone(), &["twice.y".to_string()]);
    let r = replay_on(&log, &reg(), &[], &[], &here()).unwrap();
    assert!(r.divergence.is_none());
    assert_eq!(r.not_portable.len(), 1);
    assert!(!r.not_portable[0].fed);
    let r = replay_on(&log, &reg(), &k("2.5"), &[], &here()).unwrap();
    assert_eq!(r.divergence.expect("re-executed").block, "twice");
}

/// A copy of a log without its `dart.platform` record, as written before it existed.
fn without_platform_record(log: &[u8]) -> Vec<u8> {
    let summary = mcap::read::Summary::read(log).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("dart")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for m in mcap::MessageStream::new(log).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    for index in &summary.metadata_indexes {
        let md = mcap::read::metadata(log, index).unwrap();
        if md.name != "dart.platform" {
            w.write_metadata(&md).unwrap();
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn a_log_without_platform_record_is_compared_as_before() {
    let src = mem(&[("g.ron", GRAPH)]);
    let g = graph::load_checked(&src, "g.ron", &reg(), &[]).unwrap();
    let end = g.time.ticks(2.0).unwrap();
    let mut rt = Runtime::new(g, 4).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &rt.graph, 4, &[]).unwrap();
    rec.set_platform(drone());
    let e = rt.run_until(end, &mut rec);
    let bytes = rec.finish(&e).unwrap().unwrap().into_inner();
    let log = Log::parse(&without_platform_record(&bytes)).unwrap();
    assert_eq!(log.platform, None);
    let r = replay_on(&log, &reg(), &k("2.5"), &[], &here()).unwrap();
    assert!(r.platform_differences.is_empty() && r.not_portable.is_empty());
    assert_eq!(r.divergence.expect("amp compared").block, "amp");
}
