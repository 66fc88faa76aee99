//! Hardware in the loop over UDP (docs/hil.md, thesis 5.9-5.10): the drone's own graph
//! in one process, the simulator in another (or on another machine), in lockstep.
//!
//! * The **server** (`dart sim-server`) runs a mission graph that contains the drone's
//!   blocks and the simulator (`hil_dart2.ron`: dart2_drone.ron without its devices, and
//!   in their place the plant, the sensors, the camera model and the mid-level board),
//!   with the drone's blocks fed from the network.
//! * The **drone** (`dart run dart2_drone --lockstep --sim ADDR`) runs its graph
//!   unchanged; each device node (and every block the server says it models, such as the
//!   detector with modelled vision) is fed from the network instead of a device.
//!
//! **Lockstep.** Under LET a release at tick `r` publishes at `r + deadline`, so when a
//! side has run every tick before `a`, it knows every publication due in
//! `[a, a + W)` for `W` the smallest deadline of the producers whose wires cross
//! ([`dart_framework::exec::Runtime::pending_before`]). Both sides exchange those, for
//! window after window, before either runs it: each consumer sees every crossing sample
//! at its tick, as in one process, and the two logs equal the in-process run
//! publication for publication. A lost datagram is asked for again ([`link`]).

pub mod launch;
pub mod link;
pub mod proto;
pub mod rt;

use dart_framework::Tick;
use dart_framework::exec::{Injection, Observer, RunEnd, Runtime};
use link::{Link, LinkError, Sample};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap};

/// A block of the drone's graph, as the handshake compares it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockInfo {
    pub name: String,
    pub kind: String,
    pub rate_hz: u32,
    /// LET deadline, ticks of the sender's time base.
    pub deadline_ticks: u64,
    /// The parameters as the checked graph holds them (every default filled in).
    pub params: String,
    /// A device node: fed from the network.
    pub device: bool,
}

/// A channel (output port) of the drone's graph and the inputs it feeds.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelInfo {
    pub name: String,
    pub msg: String,
    pub producer: String,
    /// `block.port` of every input it feeds.
    pub consumers: Vec<String>,
}

/// `Hello`: the drone asks for a session.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Hello {
    /// The dart version of the drone's binary.
    pub dart: String,
    pub graph: String,
    pub seed: u64,
    /// End of the run, seconds of logical time.
    pub duration_s: f64,
    pub base_hz: u64,
    pub blocks: Vec<BlockInfo>,
    pub channels: Vec<ChannelInfo>,
    /// Real time: the server paces on the wall clock (docs/hil.md); else lockstep.
    #[serde(default)]
    pub realtime: bool,
}

/// `Welcome`: the plan of the session.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Welcome {
    /// The time base of every tick on the wire (the server's graph's).
    pub base_hz: u64,
    /// Wire ticks per drone tick.
    pub scale: u64,
    /// The window length, wire ticks.
    pub window: u64,
    /// The end tick of the run, wire ticks.
    pub end_tick: u64,
    /// Second boundaries (wire ticks per second): no window crosses one, so the server
    /// decides on the mission's end where `dart sim` does.
    pub chunk: u64,
    /// Drone blocks the server models: the drone feeds them from the network.
    pub replace: Vec<String>,
    /// Drone channels the server feeds; wire channel = index.
    pub receive: Vec<String>,
    /// Drone channels the drone sends; wire channel = index.
    pub send: Vec<String>,
}

/// The server's side of a plan: which of its channels each wire channel is.
pub struct ServerPlan {
    pub welcome: Welcome,
    /// Per wire channel of `Welcome::receive`: the server channel that feeds it.
    pub feeds: Vec<usize>,
    /// Per wire channel of `Welcome::send`: the server channel it is injected into.
    pub fed: Vec<usize>,
    /// The server blocks that are the drone's (fed from the network).
    pub drone_blocks: Vec<usize>,
}

/// What a drone tells the server about its graph.
pub fn hello(rt: &Runtime, graph: &str, seed: u64, duration_s: f64) -> Hello {
    let g = &rt.graph;
    let w = rt.wiring();
    let blocks = g
        .blocks
        .iter()
        .map(|b| BlockInfo {
            name: b.name.clone(),
            kind: b.kind.clone(),
            rate_hz: b.rate_hz,
            deadline_ticks: b.deadline_ticks,
            params: format!("{:?}", b.params),
            device: b.driver.is_some(),
        })
        .collect();
    let channels = w
        .channels
        .iter()
        .map(|c| ChannelInfo {
            name: c.name.clone(),
            msg: c.msg.name.to_string(),
            producer: g.blocks[c.block].name.clone(),
            consumers: c
                .readers
                .iter()
                .map(|r| {
                    format!(
                        "{}.{}",
                        g.blocks[r.block].name, g.blocks[r.block].spec.inputs[r.port].name
                    )
                })
                .collect(),
        })
        .collect();
    Hello {
        dart: env!("CARGO_PKG_VERSION").to_string(),
        graph: graph.to_string(),
        seed,
        duration_s,
        base_hz: g.time.base_hz,
        blocks,
        channels,
        realtime: false,
    }
}

/// The drone's graph on the mission's time base (`Welcome::base_hz`, a multiple of the
/// drone's: the server checked): ticks inside messages (a detection's capture tick)
/// mean the same on both sides; LET deadlines keep their length in seconds.
pub fn rebase(mut g: dart_framework::Graph, w: &Welcome) -> Result<dart_framework::Graph, String> {
    // a Welcome comes from the network: its numbers are checked before they are used
    if w.scale == 0 || g.time.base_hz.checked_mul(w.scale) != Some(w.base_hz) {
        return Err(format!(
            "the server's time base ({} Hz) is not {} times the drone's ({} Hz)",
            w.base_hz, w.scale, g.time.base_hz
        ));
    }
    if w.window == 0
        || !w.window.is_multiple_of(w.scale)
        || w.chunk < w.window
        || w.chunk > w.base_hz
    {
        return Err(format!(
            "the server's window of {} ticks is not a whole number of drone ticks \
             within its {}-tick step of at most a second ({} ticks)",
            w.window, w.chunk, w.base_hz
        ));
    }
    g.time = dart_framework::TimeBase::new(w.base_hz)
        .map_err(|e| format!("the server's time base: {e}"))?;
    for b in &mut g.blocks {
        b.deadline_ticks = b.deadline_ticks.checked_mul(w.scale).ok_or_else(|| {
            format!(
                "the deadline of `{}` overflows on the server's time base",
                b.name
            )
        })?;
    }
    Ok(g)
}

/// Turns the blocks the server models into network-fed nodes (never stepped by the
/// real-time executor; their outputs come through a source handle).
pub fn feed_from_network(g: &mut dart_framework::Graph, names: &[String]) {
    use dart_framework::DriverSpec;
    use dart_framework::driver::DeviceError;
    for b in &mut g.blocks {
        if !names.contains(&b.name) || b.driver.is_some() {
            continue;
        }
        let s = b.spec;
        let spec = DriverSpec {
            kind: s.kind,
            doc: "fed over the HIL link",
            inputs: s.inputs,
            outputs: s.outputs,
            params: s.params,
            rates: s.rates,
            default_rate: s.default_rate,
            streams: &[],
            check: |_, _| Ok(()),
            open: |_, ctx| {
                Err(DeviceError::new(
                    &ctx.name,
                    "fed over the HIL link, no device",
                ))
            },
            probe: |_, _, _| Vec::new(),
        };
        b.spec = spec.block_spec();
        b.driver = Some(spec);
    }
}

/// Matches a drone's graph against the server's mission graph (`rt`): the drone's
/// blocks that the mission has must be the same blocks; the drone's devices and the
/// blocks the mission lacks are fed by the server, through the channel the mission
/// wires to their consumers; what the mission's simulator reads from drone blocks is
/// sent by the drone. `mirror`: drone channels the server wants besides (its summary
/// table). An error says what does not fit.
pub fn plan(rt: &Runtime, h: &Hello, mirror: &[&str]) -> Result<ServerPlan, String> {
    let g = &rt.graph;
    let w = rt.wiring();
    let base = g.time.base_hz;
    if h.base_hz == 0 || !base.is_multiple_of(h.base_hz) {
        return Err(format!(
            "the drone's time base ({} Hz) does not divide the mission's ({base} Hz): its \
             rates are not the mission's",
            h.base_hz
        ));
    }
    let scale = base / h.base_hz;
    // the drone's blocks that the mission has, compared one by one
    let mut drone_blocks = Vec::new();
    let mut replace = Vec::new();
    for b in &h.blocks {
        match g.block(&b.name) {
            Some(i) if !b.device => {
                let m = &g.blocks[i];
                let mine = (
                    m.kind.as_str(),
                    m.rate_hz,
                    m.deadline_ticks,
                    format!("{:?}", m.params),
                );
                let theirs = (
                    b.kind.as_str(),
                    b.rate_hz,
                    b.deadline_ticks.saturating_mul(scale),
                    b.params.clone(),
                );
                if mine != theirs {
                    return Err(format!(
                        "block `{}` of {} differs from the mission's: {} at {} Hz, deadline {} \
                         ticks, {} here; {} at {} Hz, deadline {} ticks, {} there",
                        b.name,
                        h.graph,
                        mine.0,
                        mine.1,
                        mine.2,
                        mine.3,
                        theirs.0,
                        theirs.1,
                        theirs.2,
                        theirs.3
                    ));
                }
                drone_blocks.push(i);
            }
            Some(_) => {
                return Err(format!(
                    "`{}` is a device of {} and a block of the mission: rename one",
                    b.name, h.graph
                ));
            }
            None if b.device => {}
            None => replace.push(b.name.clone()),
        }
    }
    let local: BTreeSet<String> = drone_blocks
        .iter()
        .map(|&i| g.blocks[i].name.clone())
        .collect();
    let fed_by_net = |producer: &str| !local.contains(producer);
    // inputs of the mission: `block.port` -> channel
    let mut feeding: HashMap<String, usize> = HashMap::new();
    for (ci, c) in w.channels.iter().enumerate() {
        for r in &c.readers {
            let b = &g.blocks[r.block];
            feeding.insert(format!("{}.{}", b.name, b.spec.inputs[r.port].name), ci);
        }
    }
    let drone_block = |ci: usize| drone_blocks.contains(&w.channels[ci].block);
    // what the server feeds: drone channels produced by a device (or a modelled block)
    // that drone blocks read
    let (mut receive, mut feeds) = (Vec::new(), Vec::new());
    let mut covered: BTreeSet<String> = BTreeSet::new();
    for c in &h.channels {
        if !fed_by_net(&c.producer) || c.consumers.is_empty() {
            continue;
        }
        let consumers: Vec<&String> = c
            .consumers
            .iter()
            .filter(|x| x.split('.').next().is_some_and(|b| local.contains(b)))
            .collect();
        if consumers.is_empty() {
            continue;
        }
        let mut src: Option<usize> = None;
        for x in &consumers {
            let Some(&ci) = feeding.get(x.as_str()) else {
                return Err(format!(
                    "{} feeds `{x}` from `{}`, which the mission leaves unconnected",
                    h.graph, c.name
                ));
            };
            if drone_block(ci) {
                return Err(format!(
                    "{} feeds `{x}` from its device `{}`, the mission from the drone block \
                     `{}`",
                    h.graph, c.name, w.channels[ci].name
                ));
            }
            if src.is_some_and(|s| s != ci) {
                return Err(format!(
                    "{} feeds {} from one device output (`{}`), the mission from two",
                    h.graph,
                    consumers
                        .iter()
                        .map(|s| format!("`{s}`"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    c.name
                ));
            }
            src = Some(ci);
        }
        let Some(ci) = src else { continue };
        if w.channels[ci].msg.name != c.msg {
            return Err(format!(
                "`{}` of {} carries {}, the mission's `{}` {}",
                c.name, h.graph, c.msg, w.channels[ci].name, w.channels[ci].msg.name
            ));
        }
        covered.extend(consumers.into_iter().cloned());
        receive.push(c.name.clone());
        feeds.push(ci);
    }
    // every drone-block input the simulator feeds must be fed over the network
    for (x, &ci) in &feeding {
        let b = x.split('.').next().unwrap_or_default();
        if local.contains(b) && !drone_block(ci) && !covered.contains(x) {
            return Err(format!(
                "the mission feeds `{x}` from `{}`, but in {} no device feeds it",
                w.channels[ci].name, h.graph
            ));
        }
    }
    // what the drone sends: its blocks' channels that simulator blocks read (and the
    // mirrored ones)
    let names: HashMap<&str, &ChannelInfo> =
        h.channels.iter().map(|c| (c.name.as_str(), c)).collect();
    let (mut send, mut fed) = (Vec::new(), Vec::new());
    for (ci, c) in w.channels.iter().enumerate() {
        if !drone_block(ci) {
            continue;
        }
        let to_sim = c.readers.iter().any(|r| !drone_blocks.contains(&r.block));
        if !to_sim && !mirror.contains(&c.name.as_str()) {
            continue;
        }
        if !names.contains_key(c.name.as_str()) {
            return Err(format!("{} has no channel `{}`", h.graph, c.name));
        }
        send.push(c.name.clone());
        fed.push(ci);
    }
    // the window: the smallest deadline of a producer whose wire crosses, in whole
    // drone ticks
    let window = feeds
        .iter()
        .chain(&fed)
        .map(|&ci| w.channels[ci].deadline)
        .min()
        .unwrap_or(base)
        .min(base);
    let window = window / scale * scale;
    if window == 0 {
        return Err("a crossing wire's deadline is shorter than one tick of the drone".into());
    }
    let end_tick = g
        .time
        .ticks(h.duration_s)
        .map_err(|e| format!("duration {} s: {e}", h.duration_s))?;
    Ok(ServerPlan {
        welcome: Welcome {
            base_hz: base,
            scale,
            window,
            end_tick,
            chunk: base,
            replace,
            receive,
            send,
        },
        feeds,
        fed,
        drone_blocks,
    })
}

/// One side's view of the wire channels: what it sends (local channel per wire
/// channel) and where what it receives goes.
pub struct Side {
    /// Local channel of each wire channel this side sends.
    pub send: Vec<usize>,
    /// Local channel of each wire channel this side receives.
    pub recv: Vec<usize>,
    /// Wire ticks per local tick.
    pub scale: u64,
}

/// How a lockstep session ended.
#[derive(Debug)]
pub struct SessionEnd {
    pub end: RunEnd,
    pub windows: u64,
}

/// Decides, between windows, whether this side wants to stop at wire tick `a` (the
/// server: the mission has been over long enough).
pub trait Stopper {
    fn stop_at(&mut self, wire_tick: Tick) -> bool;
}

impl<F: FnMut(Tick) -> bool> Stopper for F {
    fn stop_at(&mut self, t: Tick) -> bool {
        self(t)
    }
}

/// Runs `rt` window after window against the peer behind `link` (both sides call this
/// with the same plan) until the end tick or either side stops.
pub fn run_lockstep<O: Observer + ?Sized>(
    rt: &mut Runtime,
    link: &mut Link,
    side: &Side,
    plan: &Welcome,
    obs: &mut O,
    stopper: &mut dyn Stopper,
) -> Result<SessionEnd, LinkError> {
    let mut k = 0u64;
    let mut a: Tick = 0;
    let mut end = RunEnd::Duration { tick: 0 };
    let mut ended = false;
    link.base_hz = plan.base_hz;
    let mut bytes = Vec::new();
    loop {
        let b = (a + plan.window)
            .min((a / plan.chunk + 1) * plan.chunk)
            .min(plan.end_tick.max(a + 1));
        let local_b = b.div_ceil(side.scale);
        let stop = ended || a >= plan.end_tick || stopper.stop_at(a);
        let mut out = Vec::new();
        if !stop {
            for (at, ch, slot) in rt.pending_before(local_b) {
                if let Some(wire) = side.send.iter().position(|&c| c == ch) {
                    bytes.clear();
                    slot.encode(&mut bytes);
                    out.push(Sample {
                        channel: wire as u16,
                        tick: at * side.scale,
                        bytes: bytes.clone(),
                    });
                }
            }
            out.sort_by_key(|s| (s.tick, s.channel));
        }
        link.window_tick = a;
        let (got, peer_stop) = link.exchange(k, &out, stop, side.recv.len())?;
        k += 1;
        if stop || peer_stop {
            if !ended {
                end = RunEnd::Duration {
                    tick: rt.now().max(a.div_ceil(side.scale)),
                };
            }
            link.close(k, std::time::Duration::from_millis(500))?;
            return Ok(SessionEnd { end, windows: k });
        }
        let mut inj: Vec<Injection> = got
            .into_iter()
            .map(|s| Injection {
                tick: s.tick.div_ceil(side.scale),
                channel: side.recv[usize::from(s.channel)],
                bytes: s.bytes,
            })
            .collect();
        inj.sort_by_key(|i| (i.tick, i.channel));
        rt.inject(inj);
        let r = rt.run_until(local_b, obs);
        if !matches!(r, RunEnd::Duration { .. }) {
            end = r;
            ended = true;
        } else {
            end = r;
        }
        a = b;
    }
}
