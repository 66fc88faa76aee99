//! `dart sim-server`: the simulator half of a hardware-in-the-loop session over UDP
//! (docs/hil.md). Serves the mission graph with the drone's blocks fed from the
//! network; the drone runs `dart run DRONE_GRAPH --lockstep --sim ADDR`.

use crate::sim::metrics::{Channels, Tracker};
use crate::sim::{Scenario, Vision};
use clap::Args;
use dart::hil::link::{Counters, Link, NetFaults, size_buffers};
use dart::hil::proto::{self, Kind};
use dart::hil::rt::{Reassembly, SafeWatch, describe, split, total};
use dart::hil::{self, Hello, Side};
use dart::load::load_runnable;
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::exec::{Fanout, Observer, RunEnd, Runtime};
use dart_framework::graph::Override;
use dart_framework::msg::{AnySlot, MissionStatus, Slot};
use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};
use std::rc::Rc;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct SimServerArgs {
    /// Mission to serve: the gate mission of chapter 5 (hil_dart2.ron, for
    /// dart2_drone.ron) or the line mission of chapter 4 (hil_dart12.ron, for
    /// dart12_drone.ron).
    #[arg(long, value_enum, default_value = "gates")]
    pub scenario: Scenario,
    /// Camera data for the drone: modelled detections (the drone's detector is fed from
    /// the network), or rendered 660x660 frames (chunked into datagrams) for the drone's
    /// own detector.
    #[arg(long, value_enum, default_value = "modelled")]
    pub vision: Vision,
    /// Address to listen on (`0.0.0.0:5760` to serve another machine).
    #[arg(long, default_value = "127.0.0.1:5760")]
    pub bind: String,
    /// Serve one session, then exit (with its verdict); without it, serve until Ctrl-C.
    #[arg(long)]
    pub once: bool,
    /// Record every wire the server sees to this MCAP log.
    #[arg(long, value_name = "LOG")]
    pub record: Option<String>,
    /// End a session whose drone sends nothing for this long, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    /// Test shim on what the server sends: `loss=0.1,reorder=0.05,dup=0.02,delay=5ms`.
    #[arg(long, value_name = "FAULTS")]
    pub net_faults: Option<NetFaults>,
    /// Print the summary (mission table, link counters, speed) as JSON.
    #[arg(long)]
    pub json: bool,
    /// Override a parameter of the mission graph: BLOCK.NAME=VALUE (RON), repeatable.
    #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
    pub params: Vec<Override>,
}

/// A mission the server serves: its graph, the drone graph it is for, and the channels
/// of its mission table (those of `dart sim --scenario`).
struct Mission {
    graph: &'static str,
    drone: &'static str,
    /// (estimate, set-point, status) channels, as `dart sim` reads them.
    table: [&'static str; 3],
    /// Drone channels the drone sends besides what the simulator reads: the table's.
    mirror: &'static [&'static str],
}

/// The mission graph of a scenario served over UDP.
fn mission(s: Scenario, v: Vision) -> Result<Mission, Error> {
    match (s, v) {
        (Scenario::Gates, v) => Ok(Mission {
            graph: match v {
                Vision::Modelled => "hil_dart2.ron",
                Vision::Rendered => "hil_dart2_rendered.ron",
            },
            drone: "dart2_drone",
            table: ["t265.pose", "planner.setpoint", "planner.status"],
            mirror: &["planner.setpoint", "planner.status"],
        }),
        (Scenario::Line, Vision::Modelled) => Ok(Mission {
            graph: "hil_dart12.ron",
            drone: "dart12_drone",
            table: ["estimator.pose", "trajectory.setpoint", "trajectory.status"],
            mirror: &["estimator.pose", "trajectory.setpoint", "trajectory.status"],
        }),
        (Scenario::Line, Vision::Rendered) => Err(Error::Input(
            "dart sim-server --scenario line serves modelled detections (hil_dart12.ron, for \
             dart12_drone.ron); rendered frames are served for --scenario gates \
             (hil_dart2_rendered.ron)"
                .into(),
        )),
        (Scenario::Hover, _) => Err(Error::Input(
            "dart sim-server serves --scenario gates or line; the hover is `dart sim \
             --scenario hover`"
                .into(),
        )),
    }
}

/// What one session did (`--json`).
#[derive(serde::Serialize)]
struct SessionSummary {
    mission: crate::sim::Summary,
    peer: String,
    realtime: bool,
    windows: u64,
    speed_factor: f64,
    link: Counters,
    /// Bad datagrams dropped before the session started (while waiting for `Hello`).
    before_session: Counters,
}

pub fn sim_server(a: SimServerArgs) -> Result<Exit, Error> {
    dart::load::timeout_seconds("timeout", a.timeout)?;
    let m = mission(a.scenario, a.vision)?;
    let name = m.graph;
    // the mission must load before anyone is served
    load_runnable(name, &a.params)?;
    let sock =
        UdpSocket::bind(&a.bind).map_err(|e| Error::Input(format!("--bind {}: {e}", a.bind)))?;
    let (rcv, snd) = size_buffers(&sock, 8 << 20);
    let addr = sock.local_addr().map_err(Error::run)?;
    eprintln!(
        "dart sim-server: {name} on udp {addr} (receive buffer {rcv} B, send {snd} B); \
         drone: dart run {} --lockstep --sim {addr}",
        m.drone
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) =
            ctrlc::set_handler(move || stop.store(true, std::sync::atomic::Ordering::Release))
        {
            eprintln!("warning: cannot install the Ctrl-C handler: {e}");
        }
    }
    loop {
        let mut before = Counters::default();
        let Some((hello, peer, session)) = wait_hello(&sock, &mut before, &stop)? else {
            return Ok(Exit::Ok);
        };
        if before.dropped_bad() > 0 {
            eprintln!(
                "dropped {} bad datagrams before the session: {} of another protocol, {} of \
                 another version, {} truncated, {} with a bad CRC, {} of an unknown kind",
                before.dropped_bad(),
                before.other_protocol,
                before.bad_version,
                before.truncated,
                before.bad_crc,
                before.unknown_kind
            );
        }
        match serve(&a, &m, &sock, hello, peer, session, before) {
            Ok(exit) if a.once => return Ok(exit),
            Err(e) if a.once => return Err(e),
            Ok(_) => {}
            Err(e) => eprintln!("{}", e.report()),
        }
    }
}

/// Waits for a drone's `Hello` (counting everything else); None on Ctrl-C.
fn wait_hello(
    sock: &UdpSocket,
    c: &mut Counters,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Option<(Hello, SocketAddr, u32)>, Error> {
    let mut buf = vec![0u8; 65_536];
    // a session's link made the socket (shared with this handle) non-blocking
    sock.set_nonblocking(false).map_err(Error::run)?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(Error::run)?;
    loop {
        if stop.load(std::sync::atomic::Ordering::Acquire) {
            return Ok(None);
        }
        let (n, from) = match sock.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => return Err(Error::run(e)),
        };
        match proto::decode(&buf[..n]) {
            Err(b) => c.count_bad(b),
            Ok((h, p)) if h.kind == Kind::Hello => match serde_json::from_slice::<Hello>(p) {
                Ok(hello) => return Ok(Some((hello, from, h.session))),
                Err(_) => c.truncated += 1,
            },
            // the tail of a session that ended
            Ok(_) => c.stale += 1,
        }
    }
}

fn serve(
    a: &SimServerArgs,
    m: &Mission,
    sock: &UdpSocket,
    hello: Hello,
    peer: SocketAddr,
    session: u32,
    before: Counters,
) -> Result<Exit, Error> {
    let name = m.graph;
    let graph = load_runnable(name, &a.params)?;
    let base_hz = graph.time.base_hz;
    let mut rt = Runtime::new(graph, hello.seed).map_err(Error::input)?;
    let sock = sock.try_clone().map_err(Error::run)?;
    let faults = a.net_faults.unwrap_or_default();
    let mut link = Link::new(
        sock,
        peer,
        session,
        Duration::from_secs_f64(a.timeout),
        faults,
        hello.seed,
    );
    let plan = match hil::plan(&rt, &hello, m.mirror) {
        Ok(p) => p,
        Err(why) => {
            let dg = link.datagram(Kind::Refuse, 0, why.as_bytes());
            link.send(&dg).map_err(Error::run)?;
            link.flush().map_err(Error::run)?;
            return Err(Error::Input(format!(
                "refused {} from {peer}: {why}",
                hello.graph
            )));
        }
    };
    let json = serde_json::to_vec(&plan.welcome).map_err(Error::run)?;
    let welcome = link.datagram(Kind::Welcome, 0, &json);
    link.send(&welcome).map_err(Error::run)?;
    link.welcome = Some(welcome);
    for &b in &plan.drone_blocks {
        rt.replace_with_feed(b);
    }
    eprintln!(
        "session with {peer}: {} (seed {}), window {} ticks of {base_hz} Hz, {} channels in, {} out",
        hello.graph,
        hello.seed,
        plan.welcome.window,
        plan.fed.len(),
        plan.feeds.len()
    );
    let ch = |n: &str| {
        rt.channel(n)
            .ok_or_else(|| Error::Input(format!("{name} has no channel `{n}`")))
    };
    let channels = Channels {
        truth: ch("plant.state")?,
        estimate: ch(m.table[0])?,
        setpoint: ch(m.table[1])?,
        status: rt.channel(m.table[2]),
    };
    let mut tracker = Tracker::new(channels, base_hz);
    let mut rec = match &a.record {
        Some(p) => Some(create_log(p, &rt.graph, hello.seed, &[])?),
        None => None,
    };
    let side = Side {
        send: plan.feeds.clone(),
        recv: plan.fed.clone(),
        scale: 1,
    };
    let wall = Instant::now();
    // `dart sim`'s end: 3 s of logical time after the mission reported complete,
    // looked at on second boundaries
    let linger = 3.0;
    let complete = Rc::new(Cell::new(None::<f64>));
    let mut watch = Complete {
        status: channels.status,
        base_hz,
        at: complete.clone(),
    };
    let mut safe = SafeWatch::new(&rt.graph, rt.wiring());
    let last_heard = safe.last_heard.clone();
    let result = {
        let mut obs = Fanout::new()
            .with(&mut tracker)
            .with(rec.as_mut())
            .with(&mut watch)
            .with(&mut safe);
        let mut stopper = |t: u64| {
            t.is_multiple_of(base_hz)
                && complete
                    .get()
                    .is_some_and(|c| t as f64 / base_hz as f64 >= c + linger)
        };
        if hello.realtime {
            run_realtime(
                &mut rt,
                &mut link,
                &plan,
                &mut obs,
                &mut stopper,
                &last_heard,
            )
        } else {
            hil::run_lockstep(
                &mut rt,
                &mut link,
                &side,
                &plan.welcome,
                &mut obs,
                &mut stopper,
            )
        }
    };
    let session = match result {
        Ok(s) => s,
        Err(e) => {
            if let Some(r) = rec.as_mut() {
                let end = RunEnd::Stopped {
                    tick: rt.now(),
                    reason: format!("HIL link: {e}"),
                };
                let _ = r.finish(&end);
            }
            let mut msg = format!("session with {peer}: {e}");
            if hello.realtime {
                // what the mission's safe behaviours did once the drone went quiet
                let heard = safe.heard();
                msg.push_str(&format!(
                    "; the drone's last datagram at {:.3} s; safe behaviours since: {}",
                    heard as f64 / base_hz as f64,
                    describe(&safe.after(heard), base_hz)
                ));
            }
            return Err(Error::Run(msg));
        }
    };
    if let RunEnd::Stopped { tick, reason } = &session.end {
        eprintln!(
            "the mission stopped at {:.3} s: {reason}",
            *tick as f64 / base_hz as f64
        );
    }
    if let Some(r) = rec.as_mut() {
        r.finish(&session.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
    }
    if let RunEnd::Fault(f) = &session.end {
        return Err(Error::run(f));
    }
    let (mission, _) = crate::sim::summary_of(
        5.0,
        hello.seed,
        name.to_string(),
        &tracker,
        &session.end,
        base_hz,
        wall,
    );
    let speed_factor = mission.sim_seconds / mission.wall_seconds.max(1e-9);
    let completed = mission.completed;
    let s = SessionSummary {
        peer: peer.to_string(),
        realtime: hello.realtime,
        windows: session.windows,
        speed_factor,
        link: link.counters.clone(),
        before_session: before,
        mission,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s).map_err(Error::run)?);
    } else {
        print!("{}", crate::sim::table(&s.mission, 5.0));
        println!(
            "HIL {} over UDP with {}: {} windows, {:.1}x real time; datagrams {} sent, \
             {} received; {} samples sent, {} received; dropped bad {} (+{} before the \
             session), duplicates {}, stale {}; nacks {} sent, {} received, {} retransmitted",
            if s.realtime { "real time" } else { "lockstep" },
            s.peer,
            s.windows,
            s.speed_factor,
            s.link.datagrams_sent,
            s.link.datagrams_received,
            s.link.samples_sent,
            s.link.samples_received,
            s.link.dropped_bad(),
            s.before_session.dropped_bad(),
            s.link.duplicates,
            s.link.stale,
            s.link.nacks_sent,
            s.link.nacks_received,
            s.link.retransmitted
        );
    }
    Ok(if completed { Exit::Ok } else { Exit::Negative })
}

/// Notes when the mission first reports complete (the server's end rule).
struct Complete {
    status: Option<usize>,
    base_hz: u64,
    at: Rc<Cell<Option<f64>>>,
}

impl Observer for Complete {
    fn published(&mut self, tick: u64, ch: usize, slot: &dyn AnySlot) {
        if Some(ch) != self.status || self.at.get().is_some() {
            return;
        }
        if let Some(s) = slot.as_any().downcast_ref::<Slot<MissionStatus>>()
            && s.value.complete
        {
            self.at.set(Some(tick as f64 / self.base_hz as f64));
        }
    }
}

/// Collects the publications of the channels the drone is fed.
struct Collect {
    wires: std::collections::HashMap<usize, u16>,
    out: Vec<(u16, u64, Vec<u8>)>,
}

impl Observer for Collect {
    fn published(&mut self, tick: u64, ch: usize, slot: &dyn AnySlot) {
        if let Some(&w) = self.wires.get(&ch) {
            let mut b = Vec::new();
            slot.encode(&mut b);
            self.out.push((w, tick, b));
        }
    }
}

struct Both<'a, O: Observer + ?Sized>(&'a mut O, &'a mut Collect);

impl<O: Observer + ?Sized> Observer for Both<'_, O> {
    fn published(&mut self, tick: u64, ch: usize, slot: &dyn AnySlot) {
        self.0.published(tick, ch, slot);
        self.1.published(tick, ch, slot);
    }
}

/// Real time: what the reassembly counted, into the link's counters.
fn tally(link: &mut Link, re: &mut [Reassembly]) {
    for r in re.iter_mut() {
        r.finish();
    }
    let t = total(re.iter().map(|r| r.counts));
    let c = &mut link.counters;
    c.samples_received += t.delivered;
    c.lost += t.lost;
    c.incomplete += t.incomplete;
    c.stale += t.stale;
    c.truncated += t.inconsistent;
}

/// Real time: the mission paced on the wall clock in 1 ms steps; what the drone sends
/// is published when it arrives (a sample more than one window late is counted), what
/// the drone is fed is sent when it is published, in as many chunks as it needs (a
/// rendered frame: 380); what arrives is injected only whole.
fn run_realtime<O: Observer + ?Sized>(
    rt: &mut Runtime,
    link: &mut Link,
    plan: &hil::ServerPlan,
    obs: &mut O,
    stopper: &mut dyn hil::Stopper,
    last_heard: &std::sync::atomic::AtomicU64,
) -> Result<hil::SessionEnd, dart::hil::link::LinkError> {
    use dart::hil::proto::Data;
    use dart_framework::exec::Injection;
    let w = &plan.welcome;
    let base = w.base_hz;
    let step = (base / 1000).max(1);
    let mut collect = Collect {
        wires: plan
            .feeds
            .iter()
            .enumerate()
            .map(|(i, &c)| (c, i as u16))
            .collect(),
        out: Vec::new(),
    };
    let mut index = vec![0u32; plan.feeds.len()];
    let mut re: Vec<Reassembly> = plan.fed.iter().map(|_| Reassembly::default()).collect();
    let mut heard = Instant::now();
    let timeout = link.timeout();
    // the clock starts with the drone's (docs/hil.md "Real time over UDP"): tick 0 is
    // put at the arrival of the drone's first `Data` chunk less that sample's tick
    // (moved earlier by any later chunk that arrives sooner after its tick), so
    // a drone that starts its run seconds after the handshake (`dart launch`, whose
    // nodes take that long to start) is not flown without commands meanwhile; until
    // then any datagram (the launcher's keep-alive) only keeps the session open, and
    // `--timeout` applies
    let mut start = loop {
        let Some((h, p)) = link.recv(Duration::from_millis(20))? else {
            if heard.elapsed() > timeout {
                return Err(dart::hil::link::LinkError::Silent {
                    peer: link.peer(),
                    timeout,
                    tick: 0,
                    base_hz: base,
                    seconds: 0.0,
                });
            }
            continue;
        };
        heard = Instant::now();
        match h.kind {
            Kind::Bye => {
                return Ok(hil::SessionEnd {
                    end: RunEnd::Duration { tick: 0 },
                    windows: 0,
                });
            }
            Kind::Data => {}
            _ => continue,
        }
        let Ok(d) = Data::decode(&p) else {
            link.counters.truncated += 1;
            continue;
        };
        // (at most 1 s back: the drone sends its first commands in its first control
        // periods; a larger tick is not believed)
        let back = Duration::from_secs_f64(d.tick.min(base) as f64 / base as f64);
        let start = heard.checked_sub(back).unwrap_or(heard);
        let wi = usize::from(d.channel);
        if wi >= plan.fed.len() {
            link.counters.unknown_channel += 1;
        } else if let Some((_, bytes)) = re[wi].push(&d) {
            rt.inject([Injection {
                tick: rt.now(),
                channel: plan.fed[wi],
                bytes,
            }]);
        }
        break start;
    };
    loop {
        let a = rt.now();
        if a >= w.end_tick || (a.is_multiple_of(w.chunk) && stopper.stop_at(a)) {
            break;
        }
        let b = (a + step).min(w.end_tick);
        let due = start + Duration::from_secs_f64(a as f64 / base as f64);
        // receive until the wall clock reaches tick a (at least one look at the socket)
        let mut looked = false;
        loop {
            let wait = due.saturating_duration_since(Instant::now());
            if looked && wait.is_zero() {
                break;
            }
            looked = true;
            let Some((h, p)) = link.recv(wait)? else {
                continue;
            };
            heard = Instant::now();
            match h.kind {
                Kind::Bye => {
                    tally(link, &mut re);
                    return Ok(hil::SessionEnd {
                        end: RunEnd::Duration { tick: rt.now() },
                        windows: 0,
                    });
                }
                Kind::Data => {}
                _ => {
                    link.counters.stale += 1;
                    continue;
                }
            }
            let Ok(d) = Data::decode(&p) else {
                link.counters.truncated += 1;
                continue;
            };
            // a sample leaves the drone at or after its tick: the earliest arrival less
            // tick is the drone's start (the first sample may have waited, e.g. a
            // set-point sent from the drone's observer); a tick more than 1 s ahead of
            // this clock is not believed
            if d.tick <= rt.now() + base {
                let back = Duration::from_secs_f64(d.tick as f64 / base as f64);
                if let Some(s) = heard.checked_sub(back) {
                    start = start.min(s);
                }
            }
            let wi = usize::from(d.channel);
            if wi >= plan.fed.len() {
                link.counters.unknown_channel += 1;
                continue;
            }
            last_heard.store(rt.now(), std::sync::atomic::Ordering::Release);
            let Some((tick, bytes)) = re[wi].push(&d) else {
                continue;
            };
            let now_tick = rt.now();
            if tick + w.window < now_tick {
                link.counters.late += 1;
            }
            rt.inject([Injection {
                tick: now_tick,
                channel: plan.fed[wi],
                bytes,
            }]);
        }
        if heard.elapsed() > timeout {
            tally(link, &mut re);
            return Err(dart::hil::link::LinkError::Silent {
                peer: link.peer(),
                timeout,
                tick: a,
                base_hz: base,
                seconds: a as f64 / base as f64,
            });
        }
        let r = rt.run_until(b, &mut Both(obs, &mut collect));
        if !matches!(r, RunEnd::Duration { .. }) {
            tally(link, &mut re);
            return Ok(hil::SessionEnd { end: r, windows: 0 });
        }
        for (wi, tick, bytes) in std::mem::take(&mut collect.out) {
            let mut dgs = Vec::new();
            split(wi, index[usize::from(wi)], tick, &bytes, |p| {
                dgs.push(link.datagram(Kind::Data, 0, p));
            });
            index[usize::from(wi)] += 1;
            for dg in &dgs {
                link.send(dg)?;
            }
            link.counters.samples_sent += 1;
        }
    }
    tally(link, &mut re);
    let bye = link.datagram(Kind::Bye, 0, &[]);
    for _ in 0..3 {
        link.send(&bye)?;
    }
    link.flush()?;
    Ok(hil::SessionEnd {
        end: RunEnd::Duration { tick: rt.now() },
        windows: 0,
    })
}
