//! `dart run GRAPH --sim ADDR` without `--lockstep`: the drone graph on the real-time
//! executor against `dart sim-server`, which paces on the wall clock (docs/hil.md).
//! Each sample from the server is published on its device node's output when it
//! arrives (stamped with the arrival tick, as a device's would be); what the drone's
//! device nodes drain is sent when its producer publishes it. A sample larger than one
//! datagram (a rendered frame) crosses in chunks and is published only whole
//! ([`dart::hil::rt::Reassembly`]). Samples later than one window after their tick,
//! samples lost (a gap in a channel's sample numbers) and samples dropped incomplete
//! are counted and make the run not reproducible; the graph's own safe behaviours act
//! on the stale inputs (a stale pose holds the controller, the link's mode turns manual
//! when the telemetry stops). A server silent for `--sim-timeout` ends the run with
//! an error that says when it went quiet and which safe behaviours acted.

use super::hil_run::SimLink;
use dart::hil::link::Link;
use dart::hil::proto::{self, Data, Header, Kind};
use dart::hil::rt::{Reassembly, SafeWatch, describe, split, total};
use dart::hil::{self, Welcome};
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::Tick;
use dart_framework::exec::{
    ClassLink, Fanout, Observer, RtConfig, RtExecutor, RtReport, SinkHandle, SourceHandle,
};
use dart_framework::msg::AnySlot;
use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What the real-time link counted.
#[derive(Default, Debug, Clone, serde::Serialize)]
pub struct RtCounters {
    /// Samples received whole (and published).
    pub received: u64,
    pub sent: u64,
    /// Published more than one window after their tick.
    pub late: u64,
    /// Gaps in a channel's sample numbers.
    pub lost: u64,
    /// Samples of several chunks that missed one: dropped, never published in part.
    pub incomplete: u64,
    /// Chunks older than a sample already published or dropped (reordered,
    /// duplicated).
    pub stale: u64,
    /// Datagrams that did not decode, of an unknown channel, or whose chunk contradicts
    /// its sample.
    pub bad: u64,
    /// Longest time without a datagram from the server, s.
    pub longest_silence_s: f64,
}

/// The bridge's port to the other processes, and a slot per wire channel received.
type Forward = (Box<dyn ClassLink>, Vec<Box<dyn AnySlot>>);

/// A device node's sink: (block, handle, (input port, wire channel) it drains).
type Drain = (usize, SinkHandle, Vec<(usize, u16)>);

/// Sends samples as single-chunk `Data` datagrams (real time: window 0, per-channel
/// sample numbers).
struct Sender {
    sock: Arc<UdpSocket>,
    peer: SocketAddr,
    session: u32,
    seq: AtomicU32,
    next: Vec<AtomicU32>,
    sent: AtomicU64,
}

impl Sender {
    /// Sends one sample, in as many chunks as it needs (a rendered frame: 380).
    fn send(&self, wire: u16, tick: Tick, bytes: &[u8]) {
        let Some(n) = self.next.get(usize::from(wire)) else {
            return;
        };
        let index = n.fetch_add(1, Ordering::Relaxed);
        let mut dg = Vec::with_capacity(proto::MAX_DATAGRAM);
        split(wire, index, tick, bytes, |p| {
            let h = Header {
                kind: Kind::Data,
                session: self.session,
                seq: self.seq.fetch_add(1, Ordering::Relaxed),
                window: 0,
            };
            dg.clear();
            proto::encode(&h, p, &mut dg);
            let _ = dart::hil::link::send_to(&self.sock, &dg, self.peer);
        });
        self.sent.fetch_add(1, Ordering::Relaxed);
    }
}

/// An observer handed in (the worker's recorder), in a [`Fanout`].
struct Passed<'a>(&'a mut dyn Observer);

impl Observer for Passed<'_> {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        self.0.published(tick, ch, slot);
    }
    fn released(&mut self, stamp: Tick, ch: usize, slot: &dyn AnySlot) {
        self.0.released(stamp, ch, slot);
    }
}

/// Sends the drone channels no device node drains (the mission table's set-points),
/// from the observer.
struct Mirror<'a> {
    wires: HashMap<usize, u16>,
    tx: &'a Sender,
    buf: Vec<u8>,
}

impl Observer for Mirror<'_> {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        if let Some(&w) = self.wires.get(&ch) {
            self.buf.clear();
            slot.encode(&mut self.buf);
            self.tx.send(w, tick, &self.buf);
        }
    }
}

pub fn run(
    name: &str,
    mut graph: dart_framework::Graph,
    seed: u64,
    welcome: &Welcome,
    link: Link,
    s: &SimLink<'_>,
) -> Result<Exit, Error> {
    hil::feed_from_network(&mut graph, &welcome.replace);
    let base_hz = graph.time.base_hz;
    let mut ex = RtExecutor::new(graph, seed, RtConfig::default()).map_err(Error::input)?;
    for w in ex.warnings() {
        eprintln!("warning: {w}");
    }
    let mut rec = match s.record {
        Some(p) => Some(create_log(p, &ex.graph, seed, s.wires)?),
        None => None,
    };
    dart::on_interrupt(ex.stop_handle());
    let peer = link.peer();
    eprintln!(
        "{name} against the simulator at {peer}: real time, {} channels out, {} in",
        welcome.send.len(),
        welcome.receive.len()
    );
    let (report, served) = serve(
        &mut ex,
        name,
        welcome,
        link,
        s.timeout,
        None,
        welcome.end_tick,
        rec.as_mut().map(|r| r as &mut dyn Observer),
    )?;
    if let Some(r) = rec.as_mut() {
        r.finish(&report.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
    }
    eprint!("{}", report.summary());
    served.finish(&report, s.addr, base_hz)
}

/// What the link of a real-time HIL run counted, and what it needs for its last line.
pub struct Served {
    c: RtCounters,
    silent: Option<f64>,
    safe: SafeWatch,
    peer: SocketAddr,
    window: Tick,
    timeout: Duration,
}

impl Served {
    /// Prints the link's line and verdict; the run's error when the simulator went
    /// silent or a block faulted.
    pub fn finish(&self, report: &RtReport, addr: &str, base_hz: u64) -> Result<Exit, Error> {
        let c = &self.c;
        let silent = self.silent;
        let reproducible = report.reproducible()
            && c.late == 0
            && c.lost == 0
            && c.incomplete == 0
            && silent.is_none();
        let secs = |t: Tick| t as f64 / base_hz as f64;
        eprintln!(
            "HIL real time over UDP with {}: {:.3} s; samples {} received, {} sent; late {} \
             (more than {:.1} ms after their tick), lost {}, incomplete {} (dropped: a chunk \
             missing), stale {}, bad {}; longest silence {:.3} s; {}",
            self.peer,
            secs(report.end.tick()),
            c.received,
            c.sent,
            c.late,
            self.window as f64 * 1e3 / base_hz as f64,
            c.lost,
            c.incomplete,
            c.stale,
            c.bad,
            c.longest_silence_s,
            if reproducible {
                "reproducible"
            } else {
                "NOT reproducible: late, lost or incomplete samples, a missed deadline, or a \
                 silent simulator"
            }
        );
        if let dart_framework::exec::RunEnd::Fault(f) = &report.end {
            return Err(Error::run(f));
        }
        if let Some(quiet) = silent {
            let heard = self.safe.heard();
            return Err(Error::Run(format!(
                "--sim {addr}: the simulator went silent at {:.3} s of the run (its last \
                 datagram) and sent nothing for {quiet:.1} s (--sim-timeout {:.1}): the run \
                 was ended at {:.3} s; safe behaviours on the stale inputs after {:.3} s: {}",
                secs(heard),
                self.timeout.as_secs_f64(),
                secs(report.end.tick()),
                secs(heard),
                describe(&self.safe.after(heard), base_hz)
            )));
        }
        Ok(Exit::Ok)
    }
}

/// Runs `ex` until `end` with the HIL link's threads around it: a receiver that
/// publishes what arrives on the device nodes' outputs, a sender per device node, the
/// observer's mirror of the channels no device drains. `out`: the worker's link to the
/// other processes of a `dart launch` run, through which the bridge also sends what its
/// network-fed nodes publish, and their progress. Tells the server Bye at the end.
#[allow(clippy::too_many_arguments)]
pub fn serve(
    ex: &mut RtExecutor,
    name: &str,
    welcome: &Welcome,
    link: Link,
    timeout: Duration,
    out: Option<Arc<dyn dart_framework::exec::Link>>,
    end: Tick,
    extra: Option<&mut dyn Observer>,
) -> Result<(RtReport, Served), Error> {
    let wiring = ex.wiring().clone();
    let chan = |n: &String| {
        wiring
            .channel(n)
            .ok_or_else(|| Error::Input(format!("the server names `{n}`, not a channel of {name}")))
    };
    // what arrives: wire channel -> (source handle, output port, channel)
    let mut sources: Vec<(usize, SourceHandle)> = Vec::new();
    let mut recv: Vec<(usize, usize, usize)> = Vec::new();
    for n in &welcome.receive {
        let ch = chan(n)?;
        let c = &wiring.channels[ch];
        let i = match sources.iter().position(|(b, _)| *b == c.block) {
            Some(i) => i,
            None => {
                let block = ex.graph.blocks[c.block].name.clone();
                sources.push((c.block, ex.source(&block).map_err(Error::Run)?));
                sources.len() - 1
            }
        };
        recv.push((i, c.port, ch));
    }
    // what leaves: through the sink of the device node that drains it, or the observer
    let mut sinks: Vec<Drain> = Vec::new();
    let mut mirrored: HashMap<usize, u16> = HashMap::new();
    for (w, n) in welcome.send.iter().enumerate() {
        let ch = chan(n)?;
        let reader = wiring.channels[ch]
            .readers
            .iter()
            .find(|r| ex.graph.blocks[r.block].driver.is_some())
            .copied();
        match reader {
            Some(r) => match sinks.iter_mut().find(|(b, ..)| *b == r.block) {
                Some(s) => s.2.push((r.port, w as u16)),
                None => {
                    let block = ex.graph.blocks[r.block].name.clone();
                    let h = ex.sink(&block).map_err(Error::Run)?;
                    sinks.push((r.block, h, vec![(r.port, w as u16)]));
                }
            },
            None => {
                mirrored.insert(ch, w as u16);
            }
        }
    }
    let peer = link.peer();
    let sock = Arc::new(link.socket().try_clone().map_err(Error::run)?);
    let tx = Arc::new(Sender {
        sock: sock.clone(),
        peer,
        session: link.session(),
        seq: AtomicU32::new(1 << 31),
        next: (0..welcome.send.len()).map(|_| AtomicU32::new(0)).collect(),
        sent: AtomicU64::new(0),
    });
    let stop = Arc::new(AtomicBool::new(false));
    let mut safe = SafeWatch::new(&ex.graph, &wiring);
    let last_heard = safe.last_heard.clone();
    let window = welcome.window;
    let fed_blocks: Vec<usize> = sources.iter().map(|(b, _)| *b).collect();
    // (block, period, deadline) of each network-fed node, from its first channel
    let fed_progress: Vec<(usize, Tick, Tick)> = fed_blocks
        .iter()
        .filter_map(|&b| {
            let ch = wiring.outputs(b).next()?;
            let c = &wiring.channels[ch];
            Some((b, c.period, c.deadline))
        })
        .collect();
    let (report, (mut c, silent)) = std::thread::scope(|scope| {
        // receiver: publish what arrives, whole, on the device nodes' outputs
        let rx_stop = stop.clone();
        let exec_stop = ex.stop_handle();
        let mut link = link;
        let rx = scope.spawn(move || {
            let mut c = RtCounters::default();
            let mut re: Vec<Reassembly> = recv.iter().map(|_| Reassembly::default()).collect();
            let mut heard = Instant::now();
            let mut silent = None;
            // `dart launch`: what the network-fed nodes publish goes to the other
            // processes too (the recorder), with their progress: every release before
            // now less the channel's deadline is complete (a later sample is stamped
            // after now)
            let ch_of: Vec<usize> = recv.iter().map(|r| r.2).collect();
            let mut fwd = match out.as_deref().map(|l| l.open(0, &fed_blocks, &[])) {
                Some(Ok(cl)) => Some((
                    cl,
                    ch_of
                        .iter()
                        .map(|&ch| wiring.channels[ch].msg.new_slot())
                        .collect::<Vec<_>>(),
                )),
                Some(Err(e)) => {
                    eprintln!("warning: the HIL bridge cannot reach the other processes: {e}");
                    None
                }
                None => None,
            };
            let progress = |fwd: &mut Option<Forward>, now: Tick| {
                if let Some((cl, _)) = fwd.as_mut() {
                    for &(b, period, deadline) in &fed_progress {
                        cl.completed(b, now.saturating_sub(deadline) / period.max(1));
                    }
                }
            };
            while !rx_stop.load(Ordering::Acquire) {
                let got = link.recv(Duration::from_millis(20));
                let now = sources.first().map_or(0, |(_, s)| s.now_tick());
                progress(&mut fwd, now);
                if now == 0 {
                    // the run has not started (a launched run's start time is ahead):
                    // the server's silence counts from the start
                    heard = Instant::now();
                }
                let quiet = heard.elapsed().as_secs_f64();
                let Ok(Some((h, p))) = got else {
                    c.longest_silence_s = c.longest_silence_s.max(quiet);
                    if quiet > timeout.as_secs_f64() {
                        silent = Some(quiet);
                        exec_stop.interrupt();
                        break;
                    }
                    continue;
                };
                heard = Instant::now();
                c.longest_silence_s = c.longest_silence_s.max(quiet);
                if let Some((_, src)) = sources.first() {
                    last_heard.store(src.now_tick(), Ordering::Release);
                }
                match h.kind {
                    Kind::Data => {}
                    Kind::Bye => {
                        exec_stop.interrupt();
                        break;
                    }
                    _ => continue,
                }
                let Ok(d) = Data::decode(&p) else {
                    c.bad += 1;
                    continue;
                };
                let w = usize::from(d.channel);
                let Some(&(hi, port, _)) = recv.get(w) else {
                    c.bad += 1;
                    continue;
                };
                if let Some((tick, bytes)) = re[w].push(&d)
                    && let Some(stamp) = sources[hi].1.publish_bytes(port, &bytes)
                {
                    if stamp > tick + window {
                        c.late += 1;
                    }
                    if let Some((cl, slots)) = fwd.as_mut()
                        && slots[w].decode(&bytes).is_ok()
                    {
                        cl.output(sources[hi].0, ch_of[w], stamp, &*slots[w]);
                    }
                }
                progress(&mut fwd, sources.first().map_or(0, |(_, s)| s.now_tick()));
            }
            for r in &mut re {
                r.finish();
            }
            let t = total(re.iter().map(|r| r.counts));
            c.received = t.delivered;
            c.lost = t.lost;
            c.incomplete = t.incomplete;
            c.stale = t.stale;
            c.bad += t.inconsistent;
            (c, silent)
        });
        // senders: the device nodes' inputs, when their producers publish
        for (_, mut sink, ports) in sinks {
            let tx = tx.clone();
            let stop = stop.clone();
            scope.spawn(move || {
                let keep = || !stop.load(Ordering::Acquire);
                let mut at: Tick = 0;
                let mut buf = Vec::new();
                while keep() {
                    let now = sink.now_tick();
                    let Some(t) = sink.next_publication(at.max(now.saturating_sub(1))) else {
                        break;
                    };
                    if !sink.sleep_until(t, &keep) {
                        break;
                    }
                    at = t;
                    for &(port, w) in &ports {
                        if let Some(stamp) = sink.take_bytes(port, t, &mut buf) {
                            tx.send(w, stamp, &buf);
                        }
                    }
                }
            });
        }
        let mut mirror = Mirror {
            wires: mirrored,
            tx: &tx,
            buf: Vec::new(),
        };
        let mut extra = extra.map(Passed);
        let mut obs = Fanout::new()
            .with(extra.as_mut())
            .with(&mut mirror)
            .with(&mut safe);
        let report = ex.run(end, Some(&mut obs));
        stop.store(true, Ordering::Release);
        let counts = rx.join().unwrap_or_default();
        (report, counts)
    });
    // tell the server, a few times (datagrams may be lost)
    let mut bye = Vec::new();
    proto::encode(
        &Header {
            kind: Kind::Bye,
            session: tx.session,
            seq: tx.seq.fetch_add(1, Ordering::Relaxed),
            window: 0,
        },
        &[],
        &mut bye,
    );
    for _ in 0..3 {
        let _ = dart::hil::link::send_to(&sock, &bye, peer);
    }
    c.sent = tx.sent.load(Ordering::Relaxed);
    Ok((
        report,
        Served {
            c,
            silent,
            safe,
            peer,
            window,
            timeout,
        },
    ))
}

/// `dart launch GRAPH --sim ADDR` in real time: the bridge process's run
/// ([`dart_framework::exec::ipc::RunHook`]), the threads of [`serve`] around its
/// worker's run, with what its network-fed nodes publish sent to the other processes.
pub struct RtBridge {
    welcome: Welcome,
    link: Option<Link>,
    addr: String,
    served: Option<Served>,
}

impl RtBridge {
    /// The bridge of process `process` when it is the one of a HIL run
    /// (`dart::hil::launch::link_from_env`).
    pub fn from_env(process: &str) -> Result<Option<RtBridge>, Error> {
        let Some((welcome, link)) =
            dart::hil::launch::link_from_env(process).map_err(Error::Input)?
        else {
            return Ok(None);
        };
        Ok(Some(RtBridge {
            addr: link.peer().to_string(),
            welcome,
            link: Some(link),
            served: None,
        }))
    }

    /// Prints the link's line and verdict (see [`Served::finish`]).
    pub fn finish(&self, report: &RtReport, base_hz: u64) -> Result<Exit, Error> {
        match &self.served {
            Some(s) => s.finish(report, &self.addr, base_hz),
            None => Err(Error::Run("the HIL link did not run".into())),
        }
    }
}

impl dart_framework::exec::ipc::RunHook for RtBridge {
    fn run(
        &mut self,
        ex: &mut RtExecutor,
        link: Arc<dyn dart_framework::exec::Link>,
        end: Tick,
        obs: Option<&mut dyn Observer>,
    ) -> RtReport {
        let Some(hil) = self.link.take() else {
            return ex.run(end, obs);
        };
        let timeout = hil.timeout();
        let welcome = self.welcome.clone();
        match serve(
            ex,
            "the bridge",
            &welcome,
            hil,
            timeout,
            Some(link),
            end,
            obs,
        ) {
            Ok((report, served)) => {
                self.served = Some(served);
                report
            }
            Err(e) => {
                eprintln!("HIL link: {e}");
                // (the executor has not run: its report says so, no release done)
                ex.run(0, None)
            }
        }
    }
}
