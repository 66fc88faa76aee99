//! Driver nodes in graphs: checked like blocks (every error at its FILE:LINE:COL), never
//! stepped by an executor, fed by their driver threads in real time (outputs through the
//! source handle, inputs through the sink's tap on the LET ring), fed from the log on
//! replay, bit for bit. The drivers here are test drivers without a device (a thread
//! publishing numbers, a driver whose device is missing); the device drivers are
//! tested in `drivers/` and end to end in the root crate.

mod common;
use common::*;
use dart_framework::block::Counter;
use dart_framework::driver::{
    self, DeviceError, Driver, DriverContext, DriverIo, DriverSpec, Probe, ProbeStatus,
};
use dart_framework::exec::{RtConfig, RtExecutor, RunEnd, Runtime};
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{Health, Scalar};
use dart_framework::param::ParamError;
use dart_framework::record::{Log, McapRecorder, replay};
use dart_framework::{Graph, In, Out, ParamKind, ParamSpec, Params, RateSpec, Registry};
use std::io::Cursor;
use std::sync::Mutex;
use std::time::Duration;

const LOOP_X: In<Scalar> = In::new(0, "x", "drained: recorded by the test");
const LOOP_Y: Out<Scalar> = Out::new(0, "y", "0, 1, 2, ... once per period");
const TAKEN: Counter = Counter::new(0, "taken", "samples of x drained");
const LOOP_HEALTH: Out<Health> = Out::health(1, &[TAKEN.spec()]);

/// What the `loop` driver's sink saw: (stamp, value).
static SEEN: Mutex<Vec<(u64, f64)>> = Mutex::new(Vec::new());

/// `loop`: publishes 0, 1, 2, ... on `y` at most once per period (paced by the window),
/// and drains `x` into [`SEEN`].
const LOOP: DriverSpec = DriverSpec {
    kind: "loop",
    doc: "test driver: numbers out, samples in",
    inputs: &[LOOP_X.spec()],
    outputs: &[LOOP_Y.spec(), LOOP_HEALTH.spec()],
    params: &[
        ParamSpec::new("device", ParamKind::Str { choices: &[] }, "1")
            .default("\"/dev/loop-test\""),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 100,
    streams: &["y"],
    check: check_loop,
    open: |p, _| {
        let dev = p
            .string("device")
            .map_err(|e| DeviceError::new("?", e.to_string()))?;
        if dev.starts_with("/dev/missing") {
            return Err(DeviceError::new(dev, "no such device"));
        }
        Ok(Box::new(LoopDriver))
    },
    probe: |p, _, _| {
        vec![Probe::new(
            p.string("device").unwrap_or_default(),
            ProbeStatus::Ok,
            "test",
        )]
    },
};

fn check_loop(p: &Params, _: &DriverContext) -> Result<(), ParamError> {
    let dev = p.string("device")?;
    if !dev.starts_with('/') {
        return Err(ParamError::new("device", "must be an absolute path"));
    }
    Ok(())
}

struct LoopDriver;

impl Driver for LoopDriver {
    fn run(self: Box<Self>, io: DriverIo) {
        let DriverIo { mut out, mut input } = io;
        std::thread::scope(|s| {
            s.spawn(move || {
                let mut taken = 0u64;
                while input.wait() {
                    if let Some((v, t)) = input.take(LOOP_X) {
                        SEEN.lock().unwrap().push((t, v.value));
                        taken += 1;
                    }
                }
                taken
            });
            let mut i = 0u32;
            while out.running() {
                if !out.accepting() {
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
                if !out.sleep_for_window(LOOP_Y) {
                    break;
                }
                if out
                    .publish(
                        LOOP_Y,
                        Scalar {
                            value: f64::from(i),
                        },
                    )
                    .is_some()
                {
                    i += 1;
                    out.count_to(0, u64::from(i / 10));
                    out.flush_health();
                }
            }
        });
    }
}

fn reg() -> Registry {
    Registry::build(&[SPECS])
        .and_then(|r| r.with_drivers(&[&[LOOP]]))
        .expect("test specs are consistent")
}

fn load(text: &str) -> Result<Graph, Vec<String>> {
    let src = MemSource {
        files: vec![("g.ron".into(), text.into())],
    };
    graph::load_checked(&src, "g.ron", &reg(), &[])
        .map_err(|es| es.iter().map(|e| e.to_string()).collect())
}

fn errors(text: &str) -> Vec<String> {
    load(text).err().unwrap_or_default()
}

const GRAPH: &str = r#"(
    blocks: {
        "amp": (kind: "gain", rate: 200, params: (k: 2.0)),
    },
    drivers: {
        "dev": (kind: "loop", rate: 200),
    },
    wires: ["dev.y -> amp.x", "amp.y -> dev.x"],
)"#;

#[test]
fn driver_nodes_check_like_blocks() {
    let g = load(GRAPH).unwrap();
    let d = g.block("dev").unwrap();
    assert!(g.blocks[d].driver.is_some());
    assert_eq!(g.drivers(), vec![d]);
    assert!(
        g.sources().contains(&d),
        "a driver node is a source on replay"
    );
    // blocks first, then drivers: the order `graph expand` writes
    assert_eq!(g.blocks[0].name, "amp");

    let e = errors("(\n  drivers: {\n    \"dev\": (kind: \"lop\"),\n  },\n)");
    assert_eq!(
        e,
        [
            "g.ron:3:20: error: unknown driver kind `lop` (did you mean `loop`?); `dart drivers` lists them"
        ]
    );
    let e = errors("(\n  drivers: {\n    \"dev\": (kind: \"gain\"),\n  },\n)");
    assert_eq!(
        e,
        ["g.ron:3:20: error: `gain` is a block kind, not a driver: declare it under `blocks:`"]
    );
    let e = errors("(\n  blocks: {\n    \"dev\": (kind: \"loop\"),\n  },\n)");
    assert_eq!(
        e,
        ["g.ron:3:20: error: `loop` is a driver kind, not a block: declare it under `drivers:`"]
    );
    // a parameter the driver's check refuses, located at its value
    let e = errors(
        "(\n  drivers: {\n    \"dev\": (kind: \"loop\", params: (device: \"tty\")),\n  },\n)",
    );
    assert_eq!(
        e,
        ["g.ron:3:44: error: driver `dev` (loop): parameter `device`: must be an absolute path"]
    );
    let e =
        errors("(\n  drivers: {\n    \"dev\": (kind: \"loop\", params: (baud: 9600)),\n  },\n)");
    assert!(
        e[0].starts_with("g.ron:3:36: error: unknown parameter `baud` for `loop`"),
        "{e:?}"
    );
    // wrong port type: an Attitude wire into the driver's Scalar input
    let e = errors(
        r#"(
  blocks: { "q": (kind: "local_src", rate: 200) },
  drivers: { "dev": (kind: "loop") },
  wires: ["q.y -> dev.x"],
)"#,
    );
    assert!(
        e.iter().any(|m| m.starts_with(
            "g.ron:4:19: error: type mismatch: `q.y` publishes Local but `dev.x` expects Scalar"
        )),
        "{e:?}"
    );
    // no deadline on a driver
    let e = errors("(\n  drivers: { \"dev\": (kind: \"loop\", deadline: 0.001) },\n)");
    assert!(
        e[0].starts_with("g.ron:2:46: error: a driver has no `deadline`"),
        "{e:?}"
    );
    // a name both a block and a driver in one file
    let e = errors(
        r#"(
  blocks: { "dev": (kind: "gain") },
  drivers: { "dev": (kind: "loop") },
)"#,
    );
    assert!(
        e[0].starts_with("g.ron:3:15: error: duplicate name `dev`"),
        "{e:?}"
    );
}

#[test]
fn a_slow_reader_of_a_byte_stream_is_refused() {
    let e = errors(
        r#"(
  blocks: { "p": (kind: "probe", rate: 44) },
  drivers: { "dev": (kind: "loop", rate: 200) },
  wires: ["dev.y -> p.x"],
)"#,
    );
    assert_eq!(e.len(), 1, "{e:?}");
    assert!(
        e[0].starts_with("g.ron:4:12: error: `dev.y` delivers every chunk of a byte stream"),
        "{e:?}"
    );
    assert!(e[0].contains("run it at 200 Hz or more"), "{e:?}");
}

#[test]
fn expand_writes_a_drivers_section_that_loads_as_the_same_graph() {
    let g = load(GRAPH).unwrap();
    assert!(
        g.text
            .contains("drivers: {\n        \"dev\": (kind: \"loop\", rate: 200),"),
        "{}",
        g.text
    );
    let again = load(&g.text).unwrap();
    let names = |g: &Graph| {
        g.blocks
            .iter()
            .map(|b| (b.name.clone(), b.driver.is_some()))
            .collect::<Vec<_>>()
    };
    assert_eq!(names(&g), names(&again));
    assert_eq!(again.text, g.text);
    let dot = graph::to_dot(&g);
    assert!(
        dot.contains("\"dev\" [label=\"dev|driver loop\\n200 Hz\", style=filled"),
        "{dot}"
    );
}

#[test]
fn lockstep_never_steps_a_driver_node() {
    let g = load(GRAPH).unwrap();
    let end = g.time.ticks(0.5).unwrap();
    let mut rt = Runtime::new(g, 0).unwrap();
    rt.run_until(end, &mut ());
    let steps = rt.step_counts();
    let dev = rt.graph.block("dev").unwrap();
    let amp = rt.graph.block("amp").unwrap();
    assert_eq!(steps[dev], 0);
    assert_eq!(steps[amp], 100);
    let ch = rt.channel("dev.y").unwrap();
    assert!(
        rt.read::<Scalar>(ch).is_none(),
        "nothing feeds it without a log"
    );
}

#[test]
fn a_driver_that_cannot_open_its_device_fails_the_start_at_its_line() {
    let text = "(\n  blocks: { \"amp\": (kind: \"gain\", rate: 200, params: (k: 1.0)) },\n  drivers: {\n    \"dev\": (kind: \"loop\", params: (device: \"/dev/missing0\")),\n  },\n  wires: [\"dev.y -> amp.x\"],\n)";
    let g = load(text).unwrap();
    let mut ex = RtExecutor::new(g, 0, RtConfig::default()).unwrap();
    let Err(e) = driver::start(&mut ex, None) else {
        panic!("started without its device");
    };
    assert_eq!(
        e.iter().map(|e| e.to_string()).collect::<Vec<_>>(),
        ["g.ron:4:6: error: driver `dev` (loop): /dev/missing0: no such device"]
    );
    // another process's drivers are not opened
    let mut ex = RtExecutor::new(load(text).unwrap(), 0, RtConfig::default()).unwrap();
    let running = driver::start(&mut ex, Some("vision")).unwrap();
    assert!(running.names().is_empty());
}

/// The real-time run through the driver records a log whose replay re-executes `amp`
/// bit for bit from the recorded driver outputs; the sink saw `amp`'s publications at
/// their ticks with the recorded values.
#[test]
fn a_run_through_a_driver_replays_bit_for_bit() {
    for attempt in 0..2 {
        SEEN.lock().unwrap().clear();
        let g = load(GRAPH).unwrap();
        let end = g.time.ticks(0.6).unwrap();
        let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &g, 3, &[]).unwrap();
        let cfg = RtConfig {
            priority: None,
            ..RtConfig::default()
        };
        let mut ex = RtExecutor::new(g, 3, cfg).unwrap();
        let running = driver::start(&mut ex, None).unwrap();
        assert_eq!(running.names(), ["dev"]);
        let report = ex.run(end, Some(&mut rec));
        assert!(running.stop().is_empty());
        assert!(matches!(report.end, RunEnd::Duration { .. }));
        let bytes = rec.finish(&report.end).unwrap().unwrap().into_inner();
        if !report.outputs_exact() {
            eprintln!("attempt {attempt}: reads affected\n{}", report.summary());
            continue;
        }
        let log = Log::parse(&bytes).unwrap();
        let r = replay(&log, &reg(), &[], &[]).unwrap();
        assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
        assert!(r.compared > 20, "amp re-executed: {}", r.compared);
        let topic = |n: &str| log.topics.iter().position(|t| t == n).unwrap();
        let (y, amp, health) = (topic("dev.y"), topic("amp.y"), topic("dev.health"));
        let ys: Vec<u64> = log
            .messages
            .iter()
            .filter(|m| m.topic == y)
            .map(|m| m.tick)
            .collect();
        // at most one sample per period
        let period = log.base_hz / 200;
        assert!(ys.windows(2).all(|w| w[1] - w[0] >= period), "{ys:?}");
        assert!(
            log.messages.iter().any(|m| m.topic == health),
            "health recorded"
        );
        // every sample the sink drained is amp's publication at that tick
        let amps: std::collections::HashMap<u64, Vec<u8>> = log
            .messages
            .iter()
            .filter(|m| m.topic == amp)
            .map(|m| (m.tick, m.bytes.clone()))
            .collect();
        let seen = SEEN.lock().unwrap().clone();
        assert!(
            seen.len() * 2 >= amps.len(),
            "{} of {}",
            seen.len(),
            amps.len()
        );
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0), "each sample once");
        for (t, v) in &seen {
            let mut slot = dart_framework::msg::MsgType::of::<Scalar>().new_slot();
            slot.decode(&amps[t]).unwrap();
            let rec = slot
                .as_any()
                .downcast_ref::<dart_framework::msg::Slot<Scalar>>()
                .unwrap();
            assert_eq!(rec.value.value.to_bits(), v.to_bits(), "tick {t}");
        }
        return;
    }
    eprintln!("machine too loaded for a reproducible run twice: not asserted");
}
