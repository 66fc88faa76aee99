//! Lockstep determinism, MCAP record and bit-exact replay, divergence reports,
//! damaged logs.

mod common;
use common::*;
use dart_framework::exec::Runtime;
use dart_framework::graph::Override;
use dart_framework::record::{Log, McapRecorder, replay};
use std::io::Cursor;

const GRAPH: &str = r#"(
    blocks: {
        "src": (kind: "counter", rate: 200, params: (noise: 1.0)),
        "amp": (kind: "gain", rate: 30, params: (k: 2.0)),
        "p": (kind: "probe", rate: 22),
        "stop": (kind: "stop_after", rate: 20, params: (n: 40)),
    },
    wires: ["src.y -> amp.x", "amp.y -> p.x"],
)"#;

fn record(text: &str, seed: u64, seconds: f64) -> Vec<u8> {
    let g = load(&[("g.ron", text)]).unwrap();
    let end = g.time.ticks(seconds).unwrap();
    let mut rt = Runtime::new(g, seed).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &rt.graph, seed, &[]).unwrap();
    let e = rt.run_until(end, &mut rec);
    rec.finish(&e).unwrap().unwrap().into_inner()
}

fn messages(bytes: &[u8]) -> Vec<(usize, u64, Vec<u8>)> {
    let log = Log::parse(bytes).unwrap();
    log.messages
        .into_iter()
        .map(|m| (m.topic, m.tick, m.bytes))
        .collect()
}

#[test]
fn same_seed_same_bits_other_seed_other_bits() {
    let a = messages(&record(GRAPH, 7, 1.0));
    let b = messages(&record(GRAPH, 7, 1.0));
    let c = messages(&record(GRAPH, 8, 1.0));
    assert!(a.len() > 200);
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn log_holds_graph_seed_and_end() {
    let bytes = record(GRAPH, 3, 5.0);
    let log = Log::parse(&bytes).unwrap();
    assert_eq!(log.seed, 3);
    assert_eq!(log.base_hz, 6600);
    assert!(log.stopped, "stop_after ends the run at release 40 = 2 s");
    assert_eq!(log.end_tick, 40 * 330);
    assert_eq!(log.end_reason, "done");
    assert!(log.topics.contains(&"amp.y".to_string()));
    // every message tick is a publication tick of its producer (release + period)
    let amp = log.topics.iter().position(|t| t == "amp.y").unwrap();
    for m in log.messages.iter().filter(|m| m.topic == amp) {
        assert_eq!(m.tick % 220, 0);
    }
}

#[test]
fn replay_of_an_unchanged_graph_is_bit_exact() {
    let log = Log::parse(&record(GRAPH, 5, 3.0)).unwrap();
    let r = replay(&log, &registry(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    assert!(r.compared > 100);
    assert!(r.fed > 300, "the counter's samples are fed from the log");
}

#[test]
fn overridden_parameter_reports_the_first_divergence() {
    let log = Log::parse(&record(GRAPH, 5, 3.0)).unwrap();
    let o: Override = "amp.k=2.5".parse().unwrap();
    let r = replay(&log, &registry(), &[o], &[]).unwrap();
    let d = r.divergence.expect("k changed, outputs must differ");
    // amp's release at tick 0 reads nothing (0 * k is the same for every k); its
    // release at 220 reads a non-zero sample, published at 440.
    assert_eq!(
        (d.tick, d.block.as_str(), d.port.as_str()),
        (440, "amp", "y")
    );
    let (e, a) = (d.expected.as_ref().unwrap(), d.actual.as_ref().unwrap());
    let ev: f64 = e[0].1.parse().unwrap();
    let av: f64 = a[0].1.parse().unwrap();
    assert!((av / ev - 1.25).abs() < 1e-12, "expected {ev} actual {av}");
    let text = d.to_string();
    assert!(text.starts_with("tick 440 block amp port y\n"), "{text}");
    assert!(text.contains("value: expected"), "{text}");
}

#[test]
fn override_of_an_unused_path_changes_nothing() {
    let log = Log::parse(&record(GRAPH, 5, 1.0)).unwrap();
    // mode plain -> plain: no change
    let o: Override = "amp.mode=\"plain\"".parse().unwrap();
    assert!(
        replay(&log, &registry(), &[o], &[])
            .unwrap()
            .divergence
            .is_none()
    );
}

#[test]
fn truncated_logs_are_rejected_not_panicking() {
    let bytes = record(GRAPH, 1, 0.5);
    for cut in (0..bytes.len()).step_by(7) {
        assert!(
            Log::parse(&bytes[..cut]).is_err(),
            "prefix of {cut} bytes accepted"
        );
    }
}

#[test]
fn damaged_logs_never_panic() {
    let bytes = record(GRAPH, 1, 0.5);
    let mut rejected = 0;
    for i in (0..bytes.len()).step_by(3) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        match Log::parse(&b) {
            Err(_) => rejected += 1,
            Ok(log) => {
                let _ = replay(&log, &registry(), &[], &[]);
            }
        }
    }
    assert!(rejected > 0);
}

#[test]
fn garbage_is_not_a_log() {
    assert!(Log::parse(b"").is_err());
    assert!(Log::parse(b"not an mcap file at all").is_err());
}

/// `bytes` rewritten by `f`, which sees every record (chunks flattened) and writes
/// what it wants in its place.
fn rewrite(
    bytes: &[u8],
    mut f: impl FnMut(&mut mcap::Writer<Cursor<Vec<u8>>>, mcap::records::Record<'_>),
) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .profile("dart")
        .create(Cursor::new(Vec::new()))
        .unwrap();
    for rec in mcap::read::ChunkFlattener::new(bytes).unwrap() {
        f(&mut w, rec.unwrap());
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn every_topic_is_listed_once() {
    use mcap::records::Record;
    let bytes = record(GRAPH, 3, 0.5);
    // the recorder declares each channel in its chunk and again in the summary
    let declared = mcap::read::ChunkFlattener::new(&bytes)
        .unwrap()
        .filter(|r| matches!(r, Ok(Record::Channel(_))))
        .count();
    let log = Log::parse(&bytes).unwrap();
    let mut topics = log.topics.clone();
    topics.sort();
    assert_eq!(topics, ["amp.y", "p.seen", "p.y", "src.y"]);
    assert_eq!(
        declared,
        2 * topics.len(),
        "the case of two declarations is tested"
    );

    // a log that declares one topic under two channel ids (as a merge of logs may):
    // one topic, every message on it, and the replay compares them all
    let mut n = 0;
    let twice = rewrite(&bytes, |w, rec| match rec {
        Record::Schema { header, data } => {
            w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                .unwrap();
        }
        Record::Channel(c) => {
            for id in [c.id, c.id + 100] {
                w.add_channel_with_id(id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .unwrap();
            }
        }
        Record::Message { mut header, data } => {
            n += 1;
            if n % 2 == 0 {
                header.channel_id += 100;
            }
            w.write_to_known_channel(&header, &data).unwrap();
        }
        Record::Metadata(m) => w.write_metadata(&m).unwrap(),
        _ => {}
    });
    let log2 = Log::parse(&twice).unwrap();
    assert_eq!(log2.topics, log.topics);
    assert_eq!(messages(&twice), messages(&bytes));
    let r = replay(&log2, &registry(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{:?}", r.divergence);
    assert_eq!(
        r.compared,
        replay(&log, &registry(), &[], &[]).unwrap().compared
    );
    assert!(r.compared > 0);
}
