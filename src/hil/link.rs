//! One side of a lockstep HIL session on a UDP socket: sends a window's samples,
//! collects the peer's, asks again for what is missing (`Nack`), answers the peer's
//! `Nack`s, and counts every datagram it drops (docs/hil.md).

use super::proto::{self, Bad, Data, End, Header, Kind, MAX_CHUNK, Nack};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, VecDeque};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// What a link counted (the summaries print it; a test asserts it).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    pub datagrams_sent: u64,
    pub datagrams_received: u64,
    pub samples_sent: u64,
    pub samples_received: u64,
    /// Dropped: no `DHIL` magic (another protocol).
    pub other_protocol: u64,
    /// Dropped: another protocol version.
    pub bad_version: u64,
    /// Dropped: too short, or a payload that does not fit its kind.
    pub truncated: u64,
    /// Dropped: CRC mismatch.
    pub bad_crc: u64,
    /// Dropped: a kind this version does not know.
    pub unknown_kind: u64,
    /// Dropped: a channel the session plan does not have.
    pub unknown_channel: u64,
    /// Dropped: from an address that is not the peer's.
    pub foreign_peer: u64,
    /// Dropped: of another session.
    pub wrong_session: u64,
    /// Dropped: a chunk already received.
    pub duplicates: u64,
    /// Dropped: of a window already complete or too far ahead.
    pub stale: u64,
    /// Dropped: a new sample past a window's bounds ([`MAX_WINDOW_SAMPLES`],
    /// [`MAX_WINDOW_BYTES`]): what a peer can make this side hold is bounded.
    pub over_limit: u64,
    pub nacks_sent: u64,
    pub nacks_received: u64,
    pub retransmitted: u64,
    /// The fault shim's work (`--net-faults`).
    pub fault_lost: u64,
    pub fault_duplicated: u64,
    pub fault_reordered: u64,
    pub fault_delayed: u64,
    /// Real time: samples published more than one window after their tick.
    pub late: u64,
    /// Real time: gaps in a channel's sample numbers.
    pub lost: u64,
    /// Real time: samples of several chunks that missed one (dropped, never used).
    pub incomplete: u64,
}

impl Counters {
    /// Datagrams dropped as bad input (not the shim's, not duplicates of the protocol).
    pub fn dropped_bad(&self) -> u64 {
        self.other_protocol
            + self.bad_version
            + self.truncated
            + self.bad_crc
            + self.unknown_kind
            + self.unknown_channel
            + self.foreign_peer
            + self.wrong_session
            + self.over_limit
    }

    pub fn count_bad(&mut self, b: Bad) {
        match b {
            Bad::Truncated => self.truncated += 1,
            Bad::Magic => self.other_protocol += 1,
            Bad::Version(_) => self.bad_version += 1,
            Bad::Crc => self.bad_crc += 1,
            Bad::Kind(_) => self.unknown_kind += 1,
        }
    }
}

/// The fault shim: what happens to each datagram this side sends
/// (`--net-faults loss=0.1,reorder=0.05,dup=0.02,delay=5ms`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NetFaults {
    pub loss: f64,
    pub reorder: f64,
    pub dup: f64,
    pub delay: Duration,
}

impl std::str::FromStr for NetFaults {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut f = Self::default();
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("`{part}`: expected NAME=VALUE"))?;
            let v = v.trim();
            let prob = |v: &str| -> Result<f64, String> {
                let p: f64 = v.parse().map_err(|e| format!("`{part}`: {e}"))?;
                if (0.0..=1.0).contains(&p) {
                    Ok(p)
                } else {
                    Err(format!("`{part}`: a probability in [0, 1]"))
                }
            };
            match k.trim() {
                "loss" => f.loss = prob(v)?,
                "reorder" => f.reorder = prob(v)?,
                "dup" => f.dup = prob(v)?,
                "delay" => {
                    let ms = v.strip_suffix("ms").ok_or_else(|| {
                        format!("`{part}`: a delay in milliseconds, like delay=5ms")
                    })?;
                    let ms: f64 = ms.parse().map_err(|e| format!("`{part}`: {e}"))?;
                    if !(0.0..=10_000.0).contains(&ms) {
                        return Err(format!("`{part}`: a delay in [0, 10000] ms"));
                    }
                    f.delay = Duration::from_secs_f64(ms / 1000.0);
                }
                other => {
                    return Err(format!(
                        "`{other}`: unknown fault (loss, reorder, dup, delay)"
                    ));
                }
            }
        }
        Ok(f)
    }
}

/// Why a session could not go on.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error(
        "the peer {peer} stopped answering: no datagram for {timeout:?} while waiting for \
         window {window} (tick {tick} of {base_hz} Hz, {seconds:.3} s)"
    )]
    Timeout {
        peer: SocketAddr,
        timeout: Duration,
        window: u64,
        tick: u64,
        base_hz: u64,
        seconds: f64,
    },
    #[error(
        "the peer {peer} went quiet: no datagram for {timeout:?} in real time (at tick {tick} \
         of {base_hz} Hz, {seconds:.3} s)"
    )]
    Silent {
        peer: SocketAddr,
        timeout: Duration,
        tick: u64,
        base_hz: u64,
        seconds: f64,
    },
    #[error("the peer {peer} ended the session at window {window} while this side went on")]
    PeerLeft { peer: SocketAddr, window: u64 },
    #[error("a sample of {0} bytes is larger than the protocol's limit")]
    TooLarge(usize),
}

/// A sample on the wire: wire channel, tick (server base), CDR bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    pub channel: u16,
    pub tick: u64,
    pub bytes: Vec<u8>,
}

struct Partial {
    channel: u16,
    tick: u64,
    len: usize,
    chunks: Vec<Option<Vec<u8>>>,
    have: usize,
}

/// Most samples one window may hold (a peer's datagrams cannot grow memory past it).
pub const MAX_WINDOW_SAMPLES: usize = 1 << 16;
/// Most bytes the samples of one window may declare (two of the largest samples).
pub const MAX_WINDOW_BYTES: usize = 2 * proto::MAX_SAMPLE;

#[derive(Default)]
struct Incoming {
    end: Option<End>,
    samples: BTreeMap<u32, Partial>,
    /// Sum of the samples' declared lengths.
    declared: usize,
}

impl Incoming {
    fn complete(&self) -> bool {
        self.end.is_some_and(|e| {
            self.samples.len() == e.samples as usize
                && self.samples.values().all(|p| p.have == p.chunks.len())
        })
    }

    fn missing(&self) -> Nack {
        let Some(e) = self.end else {
            return Nack {
                all: true,
                missing: Vec::new(),
            };
        };
        let mut missing = Vec::new();
        for i in 0..e.samples {
            match self.samples.get(&i) {
                // a sample never seen: its first chunk tells how many it has
                None => missing.push((i, 0)),
                Some(p) => missing.extend(
                    p.chunks
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| c.is_none())
                        .map(|(c, _)| (i, c as u16)),
                ),
            }
        }
        Nack {
            all: false,
            missing,
        }
    }
}

/// How long a lockstep side looks for the peer's datagrams before it sleeps.
const SPIN: Duration = Duration::from_micros(200);

/// How often a side that waits asks again for what it misses.
const NACK_INTERVAL: Duration = Duration::from_millis(20);

/// One side of a session.
pub struct Link {
    sock: UdpSocket,
    peer: SocketAddr,
    session: u32,
    seq: u32,
    pub counters: Counters,
    timeout: Duration,
    faults: NetFaults,
    rng: ChaCha8Rng,
    held: Option<Vec<u8>>,
    delayed: VecDeque<(Instant, Vec<u8>)>,
    /// The datagrams of the last two windows sent (a `Nack` may ask for either).
    sent: VecDeque<(u64, Vec<Vec<u8>>)>,
    incoming: BTreeMap<u64, Incoming>,
    buf: Vec<u8>,
    /// For the timeout message: the time base of wire ticks and the tick of the window.
    pub base_hz: u64,
    pub window_tick: u64,
    peer_left: Option<u64>,
    /// The server's `Welcome`, sent again when the drone repeats its `Hello` (the first
    /// `Welcome` was lost).
    pub welcome: Option<Vec<u8>>,
}

impl Link {
    pub fn new(
        sock: UdpSocket,
        peer: SocketAddr,
        session: u32,
        timeout: Duration,
        faults: NetFaults,
        fault_seed: u64,
    ) -> Self {
        // recv waits with ppoll (wait_ready): a look at the socket is one syscall
        let _ = sock.set_nonblocking(true);
        Self {
            sock,
            peer,
            session,
            seq: 0,
            counters: Counters::default(),
            timeout,
            faults,
            rng: ChaCha8Rng::seed_from_u64(fault_seed),
            held: None,
            delayed: VecDeque::new(),
            sent: VecDeque::new(),
            incoming: BTreeMap::new(),
            buf: vec![0u8; 65_536],
            base_hz: 1,
            window_tick: 0,
            peer_left: None,
            welcome: None,
        }
    }

    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    pub fn session(&self) -> u32 {
        self.session
    }

    pub fn socket(&self) -> &UdpSocket {
        &self.sock
    }

    /// One datagram of this session.
    pub fn datagram(&mut self, kind: Kind, window: u64, payload: &[u8]) -> Vec<u8> {
        let h = Header {
            kind,
            session: self.session,
            seq: self.seq,
            window,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut out = Vec::with_capacity(proto::HEADER + payload.len() + proto::CRC);
        proto::encode(&h, payload, &mut out);
        out
    }

    /// Sends through the fault shim.
    pub fn send(&mut self, dg: &[u8]) -> std::io::Result<()> {
        let f = self.faults;
        if f.loss > 0.0 && self.rng.random_bool(f.loss) {
            self.counters.fault_lost += 1;
            return Ok(());
        }
        let copies = if f.dup > 0.0 && self.rng.random_bool(f.dup) {
            self.counters.fault_duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            if !f.delay.is_zero() {
                self.counters.fault_delayed += 1;
                self.delayed
                    .push_back((Instant::now() + f.delay, dg.to_vec()));
                continue;
            }
            if f.reorder > 0.0 && self.held.is_none() && self.rng.random_bool(f.reorder) {
                // held back until after the next datagram (or the next wait)
                self.counters.fault_reordered += 1;
                self.held = Some(dg.to_vec());
                continue;
            }
            self.raw_send(dg)?;
            if let Some(h) = self.held.take() {
                self.raw_send(&h)?;
            }
        }
        Ok(())
    }

    fn raw_send(&mut self, dg: &[u8]) -> std::io::Result<()> {
        self.counters.datagrams_sent += 1;
        send_to(&self.sock, dg, self.peer)
    }

    /// Sends everything the shim holds now (before a side stops using the link).
    pub fn flush(&mut self) -> std::io::Result<()> {
        while let Some((_, dg)) = self.delayed.pop_front() {
            self.raw_send(&dg)?;
        }
        if let Some(h) = self.held.take() {
            self.raw_send(&h)?;
        }
        Ok(())
    }

    /// Sends what the shim holds whose time has come; the wait until the next one.
    pub fn pump(&mut self) -> std::io::Result<Option<Duration>> {
        let now = Instant::now();
        while self.delayed.front().is_some_and(|(t, _)| *t <= now) {
            if let Some((_, dg)) = self.delayed.pop_front() {
                self.raw_send(&dg)?;
            }
        }
        if let Some(h) = self.held.take() {
            self.raw_send(&h)?;
        }
        Ok(self
            .delayed
            .front()
            .map(|(t, _)| t.saturating_duration_since(now)))
    }

    /// Receives one datagram from the peer within `wait` (None: nothing, or dropped;
    /// zero: only what is there already).
    /// Datagrams from elsewhere, of another session, or bad are counted and dropped.
    pub fn recv(&mut self, wait: Duration) -> std::io::Result<Option<(Header, Vec<u8>)>> {
        self.recv_after(wait, Duration::ZERO)
    }

    /// [`Link::recv`] that first looks again and again for up to [`SPIN`] (yielding the
    /// processor in between) before it sleeps: in lockstep the peer's window is usually
    /// a few tens of microseconds away, and a sleeping thread's wake-up costs more than
    /// that on a loaded machine (benches/hil.rs).
    fn recv_spinning(&mut self, wait: Duration) -> std::io::Result<Option<(Header, Vec<u8>)>> {
        self.recv_after(wait, SPIN.min(wait))
    }

    fn recv_after(
        &mut self,
        wait: Duration,
        spin: Duration,
    ) -> std::io::Result<Option<(Header, Vec<u8>)>> {
        // the socket is non-blocking (Link::new): one recvfrom when a datagram is there
        // already (the common case in lockstep: the peer's window arrived while this side
        // ran its own), else one ppoll for the wait and a second recvfrom
        let mut got = self.sock.recv_from(&mut self.buf);
        if !spin.is_zero() {
            let start = Instant::now();
            while matches!(&got, Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
                && start.elapsed() < spin
            {
                std::thread::yield_now();
                got = self.sock.recv_from(&mut self.buf);
            }
        }
        let wait = wait.saturating_sub(spin);
        if !wait.is_zero()
            && matches!(&got, Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
            && wait_ready(&self.sock, libc::POLLIN, wait)?
        {
            got = self.sock.recv_from(&mut self.buf);
        }
        let (n, from) = match got {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                return Ok(None);
            }
            Err(e) => return Err(e),
        };
        if from != self.peer {
            self.counters.foreign_peer += 1;
            return Ok(None);
        }
        match proto::decode(&self.buf[..n]) {
            Err(b) => {
                self.counters.count_bad(b);
                Ok(None)
            }
            Ok((h, _)) if h.session != self.session => {
                self.counters.wrong_session += 1;
                Ok(None)
            }
            Ok((h, p)) => {
                self.counters.datagrams_received += 1;
                Ok(Some((h, p.to_vec())))
            }
        }
    }

    fn build_window(
        &mut self,
        k: u64,
        samples: &[Sample],
        stop: bool,
    ) -> Result<Vec<Vec<u8>>, LinkError> {
        let mut dgs = Vec::new();
        let mut p = Vec::with_capacity(proto::MAX_DATAGRAM);
        for (i, s) in samples.iter().enumerate() {
            if s.bytes.len() > proto::MAX_SAMPLE {
                return Err(LinkError::TooLarge(s.bytes.len()));
            }
            let n = proto::chunk_count(s.bytes.len());
            for c in 0..n {
                let from = c * MAX_CHUNK;
                let to = (from + MAX_CHUNK).min(s.bytes.len());
                p.clear();
                Data {
                    channel: s.channel,
                    chunk: c as u16,
                    chunks: n as u16,
                    index: i as u32,
                    len: s.bytes.len() as u32,
                    tick: s.tick,
                    bytes: &s.bytes[from.min(to)..to],
                }
                .encode(&mut p);
                dgs.push(self.datagram(Kind::Data, k, &p));
            }
        }
        p.clear();
        End {
            samples: samples.len() as u32,
            stop,
        }
        .encode(&mut p);
        dgs.push(self.datagram(Kind::End, k, &p));
        Ok(dgs)
    }

    fn retransmit(&mut self, window: u64, nack: &Nack) -> std::io::Result<()> {
        let Some(dgs) = self
            .sent
            .iter()
            .find(|(w, _)| *w == window)
            .map(|(_, d)| d.clone())
        else {
            return Ok(());
        };
        self.counters.nacks_received += 1;
        for dg in &dgs {
            let want = nack.all
                || match proto::decode(dg) {
                    Ok((h, p)) if h.kind == Kind::Data => Data::decode(p).is_ok_and(|d| {
                        nack.missing.contains(&(d.index, d.chunk))
                            || (d.chunk > 0 && nack.missing.contains(&(d.index, 0)))
                    }),
                    // the End goes with every answer: the peer may have lost it too
                    _ => true,
                };
            if want {
                self.counters.retransmitted += 1;
                self.send(dg)?;
            }
        }
        Ok(())
    }

    /// Handles one datagram of the session while waiting for window `k`. `max_channel`:
    /// wire channels the peer may send.
    fn handle(&mut self, k: u64, h: Header, p: &[u8], max_channel: usize) -> std::io::Result<()> {
        match h.kind {
            Kind::Data | Kind::End if h.window < k || h.window > k + 1 => {
                self.counters.stale += 1;
            }
            Kind::Data => {
                let d = match Data::decode(p) {
                    Ok(d) => d,
                    Err(b) => {
                        self.counters.count_bad(b);
                        return Ok(());
                    }
                };
                if usize::from(d.channel) >= max_channel {
                    self.counters.unknown_channel += 1;
                    return Ok(());
                }
                let w = self.incoming.entry(h.window).or_default();
                if !w.samples.contains_key(&d.index) {
                    if w.samples.len() >= MAX_WINDOW_SAMPLES
                        || w.declared + d.len as usize > MAX_WINDOW_BYTES
                    {
                        self.counters.over_limit += 1;
                        return Ok(());
                    }
                    w.declared += d.len as usize;
                }
                let part = w.samples.entry(d.index).or_insert_with(|| Partial {
                    channel: d.channel,
                    tick: d.tick,
                    len: d.len as usize,
                    chunks: vec![None; d.chunks as usize],
                    have: 0,
                });
                if part.channel != d.channel
                    || part.tick != d.tick
                    || part.len != d.len as usize
                    || part.chunks.len() != d.chunks as usize
                {
                    // inconsistent with the chunks already held: damaged beyond the CRC
                    self.counters.truncated += 1;
                    return Ok(());
                }
                let slot = &mut part.chunks[d.chunk as usize];
                if slot.is_some() {
                    self.counters.duplicates += 1;
                } else {
                    *slot = Some(d.bytes.to_vec());
                    part.have += 1;
                }
            }
            Kind::End => match End::decode(p) {
                Ok(e) => {
                    let w = self.incoming.entry(h.window).or_default();
                    if w.end.is_some() {
                        self.counters.duplicates += 1;
                    }
                    w.end = Some(e);
                }
                Err(b) => self.counters.count_bad(b),
            },
            Kind::Nack => match Nack::decode(p) {
                Ok(n) => self.retransmit(h.window, &n)?,
                Err(b) => self.counters.count_bad(b),
            },
            Kind::Bye => self.peer_left = Some(h.window),
            Kind::Hello => match self.welcome.clone() {
                Some(w) => {
                    self.counters.retransmitted += 1;
                    self.send(&w)?;
                }
                None => self.counters.stale += 1,
            },
            // a handshake datagram repeated by the network, after the handshake
            Kind::Welcome | Kind::Refuse => self.counters.stale += 1,
        }
        Ok(())
    }

    /// Window `k`: sends `samples` (and whether this side stops), returns the peer's
    /// samples in the order it sent them, and whether it stops.
    pub fn exchange(
        &mut self,
        k: u64,
        samples: &[Sample],
        stop: bool,
        max_channel: usize,
    ) -> Result<(Vec<Sample>, bool), LinkError> {
        let dgs = self.build_window(k, samples, stop)?;
        self.counters.samples_sent += samples.len() as u64;
        if self.faults == NetFaults::default() {
            // no shim: the whole window in one system call
            self.counters.datagrams_sent += dgs.len() as u64;
            send_all(&self.sock, &dgs, self.peer)?;
        } else {
            for dg in &dgs {
                self.send(dg)?;
            }
        }
        self.sent.push_back((k, dgs));
        while self.sent.len() > 2 {
            self.sent.pop_front();
        }
        let mut heard = Instant::now();
        let mut asked = Instant::now();
        loop {
            if self.incoming.get(&k).is_some_and(Incoming::complete) {
                let w = self.incoming.remove(&k).unwrap_or_default();
                self.incoming.retain(|&j, _| j > k);
                let stop = w.end.is_some_and(|e| e.stop);
                let out: Vec<Sample> = w
                    .samples
                    .into_values()
                    .map(|p| Sample {
                        channel: p.channel,
                        tick: p.tick,
                        bytes: p.chunks.into_iter().flatten().flatten().collect(),
                    })
                    .collect();
                self.counters.samples_received += out.len() as u64;
                return Ok((out, stop));
            }
            // a peer that said goodbye after sending window k still answers for it
            if let Some(w) = self.peer_left.filter(|&w| w <= k) {
                return Err(LinkError::PeerLeft {
                    peer: self.peer,
                    window: w,
                });
            }
            let next_ask = NACK_INTERVAL.saturating_sub(asked.elapsed());
            let wait = match self.pump()? {
                Some(d) => d.min(next_ask),
                None => next_ask,
            };
            if let Some((h, p)) = self.recv_spinning(wait)? {
                heard = Instant::now();
                // ask again only after 20 ms without progress on this window (a frame's
                // 380 datagrams take a while), not 20 ms after the start
                if matches!(h.kind, Kind::Data | Kind::End) && h.window == k {
                    asked = heard;
                }
                self.handle(k, h, &p, max_channel)?;
                continue;
            }
            if heard.elapsed() > self.timeout {
                return Err(LinkError::Timeout {
                    peer: self.peer,
                    timeout: self.timeout,
                    window: k,
                    tick: self.window_tick,
                    base_hz: self.base_hz,
                    seconds: self.window_tick as f64 / self.base_hz.max(1) as f64,
                });
            }
            if asked.elapsed() >= NACK_INTERVAL {
                asked = Instant::now();
                let nack = self.incoming.get(&k).map_or(
                    Nack {
                        all: true,
                        missing: Vec::new(),
                    },
                    Incoming::missing,
                );
                let mut p = Vec::new();
                nack.encode(&mut p);
                let dg = self.datagram(Kind::Nack, k, &p);
                self.counters.nacks_sent += 1;
                self.send(&dg)?;
            }
        }
    }

    /// Ends the session after `k` windows: `Bye`, then up to `linger` answering the
    /// peer's `Nack`s for the last windows until its `Bye` arrives.
    pub fn close(&mut self, k: u64, linger: Duration) -> std::io::Result<()> {
        let bye = self.datagram(Kind::Bye, k, &[]);
        self.send(&bye)?;
        let start = Instant::now();
        let mut last_bye = Instant::now();
        while start.elapsed() < linger && self.peer_left.is_none() {
            self.pump()?;
            if let Some((h, p)) = self.recv(Duration::from_millis(10))? {
                // a Nack of the last window: its End says stop, so the peer needs it
                self.handle(k + 1, h, &p, usize::MAX)?;
            }
            if last_bye.elapsed() > Duration::from_millis(50) {
                last_bye = Instant::now();
                self.send(&bye)?;
            }
        }
        self.flush()
    }
}

/// Sends one datagram on a non-blocking socket: a full send buffer is waited for (up to
/// 50 ms, then the datagram is lost as the network would lose it: in lockstep the Nack
/// brings it back); a closed port of the peer (ICMP: it may not be up yet) is no error.
pub fn send_to(sock: &UdpSocket, dg: &[u8], peer: SocketAddr) -> std::io::Result<()> {
    let mut tried = false;
    loop {
        match sock.send_to(dg, peer) {
            Ok(_) => return Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && !tried => {
                tried = true;
                wait_ready(sock, libc::POLLOUT, Duration::from_millis(50))?;
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                return Ok(());
            }
            Err(e) => return Err(e),
        }
    }
}

/// Sends datagrams to `peer` with `sendmmsg` (up to 64 a call), as [`send_to`] each: a
/// full send buffer is waited for once, then what does not fit is lost as on a network.
fn send_all(sock: &UdpSocket, dgs: &[Vec<u8>], peer: SocketAddr) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let SocketAddr::V4(v4) = peer else {
        // IPv6: one call per datagram
        for dg in dgs {
            send_to(sock, dg, peer)?;
        }
        return Ok(());
    };
    let mut addr: libc::sockaddr_in = unsafe { std::mem::zeroed() };
    addr.sin_family = libc::AF_INET as libc::sa_family_t;
    addr.sin_port = v4.port().to_be();
    addr.sin_addr.s_addr = u32::from_ne_bytes(v4.ip().octets());
    let mut rest = dgs;
    let mut waited = false;
    while !rest.is_empty() {
        let n = rest.len().min(64);
        let mut iov: Vec<libc::iovec> = rest[..n]
            .iter()
            .map(|d| libc::iovec {
                iov_base: d.as_ptr() as *mut libc::c_void,
                iov_len: d.len(),
            })
            .collect();
        // SAFETY: zeroed mmsghdr is valid; every pointer set below outlives the call
        let mut msgs: Vec<libc::mmsghdr> = (0..n).map(|_| unsafe { std::mem::zeroed() }).collect();
        for (m, v) in msgs.iter_mut().zip(iov.iter_mut()) {
            m.msg_hdr.msg_name = (&mut addr as *mut libc::sockaddr_in).cast::<libc::c_void>();
            m.msg_hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t;
            m.msg_hdr.msg_iov = v;
            m.msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: msgs holds n initialised headers pointing at live buffers and addr
        let r =
            unsafe { libc::sendmmsg(sock.as_raw_fd(), msgs.as_mut_ptr(), n as libc::c_uint, 0) };
        if r > 0 {
            rest = &rest[r as usize..];
            continue;
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            std::io::ErrorKind::Interrupted => {}
            std::io::ErrorKind::WouldBlock if !waited => {
                waited = true;
                wait_ready(sock, libc::POLLOUT, Duration::from_millis(50))?;
            }
            // lost as on a network (the Nack brings it back); a closed port of the peer
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused => {
                rest = &rest[1..];
            }
            _ => return Err(e),
        }
    }
    Ok(())
}

/// Waits until `sock` is ready for `events` (`POLLIN`, `POLLOUT`) or `wait` has passed
/// (true: ready). `ppoll`, whose timeout is a timespec: sub-millisecond waits (a
/// lockstep window's) stay short.
fn wait_ready(sock: &UdpSocket, events: libc::c_short, wait: Duration) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    let mut fd = libc::pollfd {
        fd: sock.as_raw_fd(),
        events,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: wait.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: libc::c_long::from(wait.subsec_nanos() as i32),
    };
    // SAFETY: fd points to one pollfd, ts to a timespec, the signal mask is null
    let r = unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    Ok(r > 0)
}

/// Sets the socket's receive and send buffers to `bytes` (SO_RCVBUFFORCE as root,
/// beyond `net.core.rmem_max`; else SO_RCVBUF, capped by the kernel) and returns what
/// the kernel granted (it reports twice the usable size).
pub fn size_buffers(sock: &UdpSocket, bytes: usize) -> (usize, usize) {
    use std::os::fd::AsRawFd;
    let fd = sock.as_raw_fd();
    let v = bytes.min(i32::MAX as usize) as libc::c_int;
    let set = |opt_force: libc::c_int, opt: libc::c_int| {
        let p = (&v as *const libc::c_int).cast::<libc::c_void>();
        let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: fd is an open socket; p points to a c_int of `len` bytes
        let forced = unsafe { libc::setsockopt(fd, libc::SOL_SOCKET, opt_force, p, len) };
        if forced != 0 {
            // SAFETY: as above
            unsafe { libc::setsockopt(fd, libc::SOL_SOCKET, opt, p, len) };
        }
    };
    set(libc::SO_RCVBUFFORCE, libc::SO_RCVBUF);
    set(libc::SO_SNDBUFFORCE, libc::SO_SNDBUF);
    let get = |opt: libc::c_int| -> usize {
        let mut out: libc::c_int = 0;
        let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: out and len are valid for writes of their sizes
        let r = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                opt,
                (&mut out as *mut libc::c_int).cast::<libc::c_void>(),
                &mut len,
            )
        };
        if r == 0 { out.max(0) as usize } else { 0 }
    };
    (get(libc::SO_RCVBUF), get(libc::SO_SNDBUF))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn net_faults_parse_and_bad_ones_are_named() {
        let f: NetFaults = "loss=0.1,reorder=0.05,dup=0.02,delay=5ms".parse().unwrap();
        assert_eq!(f.loss, 0.1);
        assert_eq!(f.reorder, 0.05);
        assert_eq!(f.dup, 0.02);
        assert_eq!(f.delay, Duration::from_millis(5));
        assert!(
            "loss=2"
                .parse::<NetFaults>()
                .unwrap_err()
                .contains("[0, 1]")
        );
        assert!(
            "jitter=1"
                .parse::<NetFaults>()
                .unwrap_err()
                .contains("jitter")
        );
        assert!("delay=5".parse::<NetFaults>().unwrap_err().contains("ms"));
    }

    fn pair(faults: NetFaults) -> (Link, Link) {
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (aa, ba) = (a.local_addr().unwrap(), b.local_addr().unwrap());
        let t = Duration::from_secs(5);
        (
            Link::new(a, ba, 9, t, faults, 1),
            Link::new(b, aa, 9, t, faults, 2),
        )
    }

    fn samples(k: u64, n: usize, big: bool) -> Vec<Sample> {
        (0..n)
            .map(|i| Sample {
                channel: (i % 3) as u16,
                tick: k * 100 + i as u64,
                bytes: (0..if big { 5000 + i } else { 10 + i })
                    .map(|j| (j as u64 * 31 + k + i as u64) as u8)
                    .collect(),
            })
            .collect()
    }

    /// Two links exchange 30 windows, each side on its own thread; every sample arrives
    /// whole and in order, whatever the shim does.
    fn exchange_windows(faults: NetFaults) -> (Counters, Counters) {
        let (mut a, mut b) = pair(faults);
        let t = std::thread::spawn(move || {
            for k in 0..30 {
                let (got, _) = b.exchange(k, &samples(k, 2, false), false, 3).unwrap();
                assert_eq!(got, samples(k, 4, k % 2 == 0), "window {k} at b");
            }
            b.close(30, Duration::from_millis(300)).unwrap();
            b.counters
        });
        for k in 0..30 {
            let (got, _) = a.exchange(k, &samples(k, 4, k % 2 == 0), false, 3).unwrap();
            assert_eq!(got, samples(k, 2, false), "window {k} at a");
        }
        a.close(30, Duration::from_millis(300)).unwrap();
        (a.counters, t.join().unwrap())
    }

    #[test]
    fn windows_arrive_whole_on_a_clean_link() {
        let (a, b) = exchange_windows(NetFaults::default());
        assert_eq!(a.samples_received, 60);
        assert_eq!(b.samples_received, 120);
        assert_eq!(a.dropped_bad() + b.dropped_bad(), 0);
    }

    #[test]
    fn windows_arrive_whole_through_loss_reordering_duplication_and_delay() {
        let f = NetFaults {
            loss: 0.1,
            reorder: 0.05,
            dup: 0.05,
            delay: Duration::from_millis(1),
        };
        let (a, b) = exchange_windows(f);
        assert!(a.fault_lost + b.fault_lost > 0);
        assert!(a.retransmitted + b.retransmitted > 0);
        assert!(a.duplicates + b.duplicates > 0);
    }
}
