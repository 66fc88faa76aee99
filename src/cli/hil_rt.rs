//! `dart run GRAPH --sim ADDR` without `--lockstep`: the drone graph on the real-time
//! executor against `dart sim-server`, which paces on the wall clock (docs/hil.md).
//! Each sample from the server is published on its device node's output when it
//! arrives (stamped with the arrival tick, as a device's would be); what the drone's
//! device nodes drain is sent when its producer publishes it. Samples later than one
//! window after their tick, and samples lost (a gap in a channel's sample numbers),
//! are counted and make the run not reproducible; the graph's own safe behaviours act
//! on the stale inputs (the link's mode turns manual when the telemetry stops).

use super::hil_run::SimLink;
use dart::hil::link::Link;
use dart::hil::proto::{self, Data, Header, Kind};
use dart::hil::{self, Welcome};
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::Tick;
use dart_framework::exec::{Fanout, Observer, RtConfig, RtExecutor, SinkHandle, SourceHandle};
use dart_framework::msg::AnySlot;
use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the real-time link counted.
#[derive(Default, Debug, Clone, serde::Serialize)]
pub struct RtCounters {
    pub received: u64,
    pub sent: u64,
    /// Published more than one window after their tick.
    pub late: u64,
    /// Gaps in a channel's sample numbers.
    pub lost: u64,
    /// Older than a sample already published on the channel (reordered, duplicated).
    pub stale: u64,
    pub bad: u64,
    /// Longest time without a datagram from the server, s.
    pub longest_silence_s: f64,
}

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
    fn send(&self, wire: u16, tick: Tick, bytes: &[u8]) {
        if bytes.len() > proto::MAX_CHUNK {
            return;
        }
        let Some(n) = self.next.get(usize::from(wire)) else {
            return;
        };
        let mut p = Vec::with_capacity(proto::DATA_HEADER + bytes.len());
        Data {
            channel: wire,
            chunk: 0,
            chunks: 1,
            index: n.fetch_add(1, Ordering::Relaxed),
            len: bytes.len() as u32,
            tick,
            bytes,
        }
        .encode(&mut p);
        let h = Header {
            kind: Kind::Data,
            session: self.session,
            seq: self.seq.fetch_add(1, Ordering::Relaxed),
            window: 0,
        };
        let mut dg = Vec::new();
        proto::encode(&h, &p, &mut dg);
        if self.sock.send_to(&dg, self.peer).is_ok() {
            self.sent.fetch_add(1, Ordering::Relaxed);
        }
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
    let wiring = ex.wiring().clone();
    let chan = |n: &String| {
        wiring
            .channel(n)
            .ok_or_else(|| Error::Input(format!("the server names `{n}`, not a channel of {name}")))
    };
    // what arrives: wire channel -> (source handle, output port)
    let mut sources: Vec<(usize, SourceHandle)> = Vec::new();
    let mut recv: Vec<(usize, usize)> = Vec::new();
    for n in &welcome.receive {
        let c = &wiring.channels[chan(n)?];
        let i = match sources.iter().position(|(b, _)| *b == c.block) {
            Some(i) => i,
            None => {
                let block = ex.graph.blocks[c.block].name.clone();
                sources.push((c.block, ex.source(&block).map_err(Error::Run)?));
                sources.len() - 1
            }
        };
        recv.push((i, c.port));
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
    let counters = Arc::new(Mutex::new(RtCounters::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let mut rec = match s.record {
        Some(p) => Some(create_log(p, &ex.graph, seed, s.wires)?),
        None => None,
    };
    dart::on_interrupt(ex.stop_handle());
    let window = welcome.window;
    let timeout = s.timeout;
    let report = std::thread::scope(|scope| {
        // receiver: publish what arrives on the device nodes' outputs
        let rx_stop = stop.clone();
        let rx_counters = counters.clone();
        let exec_stop = ex.stop_handle();
        let mut link = link;
        scope.spawn(move || {
            let mut last: Vec<Option<u32>> = vec![None; recv.len()];
            let mut heard = Instant::now();
            while !rx_stop.load(Ordering::Acquire) {
                let got = link.recv(Duration::from_millis(20));
                let silent = heard.elapsed().as_secs_f64();
                let Ok(Some((h, p))) = got else {
                    let mut c = rx_counters.lock().unwrap_or_else(|e| e.into_inner());
                    c.longest_silence_s = c.longest_silence_s.max(silent);
                    if silent > timeout.as_secs_f64() {
                        eprintln!(
                            "warning: the simulator at {peer} is silent for {silent:.1} s: \
                             ending the run"
                        );
                        exec_stop.interrupt();
                        break;
                    }
                    continue;
                };
                heard = Instant::now();
                let mut c = rx_counters.lock().unwrap_or_else(|e| e.into_inner());
                c.longest_silence_s = c.longest_silence_s.max(silent);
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
                let (Some(&(hi, port)), true) = (recv.get(w), d.chunks == 1) else {
                    c.bad += 1;
                    continue;
                };
                match last[w] {
                    Some(l) if d.index <= l => {
                        c.stale += 1;
                        continue;
                    }
                    Some(l) => c.lost += u64::from(d.index - l - 1),
                    None => c.lost += u64::from(d.index),
                }
                last[w] = Some(d.index);
                c.received += 1;
                if let Some(stamp) = sources[hi].1.publish_bytes(port, d.bytes)
                    && stamp > d.tick + window
                {
                    c.late += 1;
                }
            }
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
        eprintln!(
            "{name} against the simulator at {peer}: real time, {} channels out, {} in",
            welcome.send.len(),
            welcome.receive.len()
        );
        let mut obs = Fanout::new().with(rec.as_mut()).with(&mut mirror);
        let report = ex.run(welcome.end_tick, Some(&mut obs));
        stop.store(true, Ordering::Release);
        report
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
        let _ = sock.send_to(&bye, peer);
    }
    if let Some(r) = rec.as_mut() {
        r.finish(&report.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
    }
    let mut c = counters.lock().unwrap_or_else(|e| e.into_inner()).clone();
    c.sent = tx.sent.load(Ordering::Relaxed);
    eprint!("{}", report.summary());
    let reproducible = report.reproducible() && c.late == 0 && c.lost == 0;
    eprintln!(
        "HIL real time over UDP with {peer}: {:.3} s; samples {} received, {} sent; late {} \
         (more than {:.1} ms after their tick), lost {}, stale {}, bad {}; longest silence \
         {:.3} s; {}",
        report.end.tick() as f64 / base_hz as f64,
        c.received,
        c.sent,
        c.late,
        window as f64 * 1e3 / base_hz as f64,
        c.lost,
        c.stale,
        c.bad,
        c.longest_silence_s,
        if reproducible {
            "reproducible"
        } else {
            "NOT reproducible: late or lost samples, or a missed deadline"
        }
    );
    if let dart_framework::exec::RunEnd::Fault(f) = &report.end {
        return Err(Error::run(f));
    }
    Ok(Exit::Ok)
}
