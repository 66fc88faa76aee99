//! The wiring table: channel numbering, owners, readers, schedules, lookups.

mod common;
use common::*;
use dart_framework::MsgType;
use dart_framework::exec::{Reader, RtConfig, RtExecutor, Runtime, Wiring};
use dart_framework::msg::Scalar;

const GRAPH: &str = r#"(
    blocks: {
        "a": (kind: "counter", rate: 200),
        "b": (kind: "gain", rate: 44, deadline: 0.01, params: (k: 2.0)),
        "c": (kind: "probe", rate: 20),
    },
    wires: ["a.y -> b.x", "b.y -> b.fb", "a.y -> c.x"],
)"#;

#[test]
fn channels_follow_graph_order_and_list_their_readers() {
    let g = load(&[("g.ron", GRAPH)]).unwrap();
    // base = lcm(200, 44, 20) = 2200 Hz: periods 11, 50, 110 ticks
    assert_eq!(g.time.base_hz, 2200);
    let w = Wiring::new(&g);
    assert_eq!(w.len(), 4);
    let names: Vec<&str> = w.channels.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["a.y", "b.y", "c.y", "c.seen"]);
    assert_eq!(w.channel("c.seen"), Some(3));
    assert_eq!(w.channel("c.x"), None);
    assert_eq!(
        (w.outputs(0), w.outputs(1), w.outputs(2)),
        (0..1, 1..2, 2..4)
    );
    let a = &w.channels[0];
    assert_eq!((a.block, a.port, a.period, a.deadline), (0, 0, 11, 11));
    assert_eq!(
        a.readers,
        [Reader { block: 1, port: 0 }, Reader { block: 2, port: 0 }]
    );
    // 10 ms at 2200 Hz = 22 ticks
    assert_eq!((w.channels[1].period, w.channels[1].deadline), (50, 22));
    assert_eq!(w.channels[1].readers, [Reader { block: 1, port: 1 }]);
    assert!(w.channels[3].readers.is_empty());
    assert_eq!(w.inputs(1), [Some(0), Some(1)]);
    assert_eq!(w.inputs(2), [Some(0)]);
    assert!(w.inputs(0).is_empty());
    assert!(w.feeds(0, 2) && w.feeds(1, 1) && !w.feeds(1, 2) && !w.feeds(9, 0));
    assert_eq!(
        w.of_type(MsgType::of::<Scalar>()).collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
}

#[test]
fn both_executors_number_channels_by_the_table() {
    let g = load(&[("g.ron", GRAPH)]).unwrap();
    let w = Wiring::new(&g);
    let ex = RtExecutor::new(g.clone(), 0, RtConfig::default()).unwrap();
    let rt = Runtime::new(g, 0).unwrap();
    assert_eq!(rt.channel_count(), w.len());
    for (i, c) in w.channels.iter().enumerate() {
        assert_eq!(rt.channel(&c.name), Some(i));
        assert_eq!(rt.channel_name(i), c.name);
        assert_eq!(rt.channel_owner(i), (c.block, c.port));
        assert_eq!(ex.channel(&c.name), Some(i));
        assert_eq!(ex.wiring().channels[i].name, c.name);
    }
}
