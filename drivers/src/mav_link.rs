//! MAVLink transport for the pose input ([`crate::pose_input`]) and the flight-controller
//! output ([`crate::autopilot`]): UDP or a serial port, the `mavlink` crate's common
//! dialect for CRCs, payloads and encoding, and a frame scanner that *counts* what the
//! crate's own readers skip silently.
//!
//! **Addresses** ([`MavAddress`], the `mavlink` crate's notation): `udpin:HOST:PORT`
//! binds and answers whoever sent the last valid frame (a VIO or a MAVLink router
//! sending to us: PX4 SITL's offboard link sends to port 14540); `udpout:HOST:PORT`
//! sends to that address from an ephemeral port and receives the replies;
//! `serial:PATH:BAUD` uses [`crate::serial`] (8N1, exclusive).
//!
//! **Frames** (<https://mavlink.io/en/guide/serialization.html>): MAVLink 1 `FE len seq
//! sys comp msgid payload crc` and MAVLink 2 `FD len incompat compat seq sys comp
//! msgid(3) payload crc [signature 13]`, CRC-16/MCRF4XX over everything after the
//! marker plus the message's CRC_EXTRA byte. MAVLink 2 trims trailing zero bytes of
//! the payload (an ODOMETRY frame with zero covariances is 36 bytes on the wire); the
//! crate zero-extends them on parsing. The scanner ([`MavDecoder`]) finds a marker,
//! waits for the whole candidate and rejects it on a bad CRC, an unknown message id
//! (messages of other dialects such as ardupilotmega: not an error, but not readable
//! here), unsupported incompatibility flags or a payload that does not parse (an enum
//! value the dialect does not know): each rejection drops only the marker byte and
//! scans again, so a real frame overlapping a false candidate is still found (any
//! accepted frame needs a matching CRC). Signed frames are accepted without checking
//! the signature (counted). Over UDP every datagram is scanned on its own: a
//! candidate cut by the end of the datagram is *truncated*. On a serial stream a false
//! marker claiming a long frame delays the frames behind it until enough bytes have
//! arrived to reject it (at most one maximal frame, 280 bytes). MAVLink 1 frames are
//! accepted and counted (PX4 and ArduPilot answer in MAVLink 2 once they hear it).
//!
//! **Sequence numbers** are tracked per sender (system, component), up to
//! [`MAX_SOURCES`] senders: a gap counts the missing frames (`seq_lost`); a repeated
//! number (`duplicates`, a router looping a frame back) and an older number
//! (`out_of_order`, UDP reordering) are dropped, so that a consumer never sees a
//! sample older than one it already has. Three older numbers in a row are a restart
//! of the sender (its counter began again): accepted and counted in `seq_resets`.
//!
//! **Link health**: no valid frame for [`MavConfig::silence_timeout`] is reported once
//! as [`MavPoll::LinkLost`]; the next valid frame restores it.

use crate::clock::monotonic_ns;
use crate::error::{DriverError, ErrorKind, Result};
use crate::serial::{
    ReadEvent, ReopenPolicy, SerialConfig, SerialLink, SerialReader, SerialWriter,
};
use crate::stats::DriverStats;
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

/// MAVLink 1 frame marker.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 frame marker.
pub const STX_V2: u8 = 0xFD;
/// Largest frame: MAVLink 2 with a 255-byte payload and a signature.
pub const MAX_FRAME: usize = 10 + 255 + 2 + 13;
/// Senders whose sequence numbers are tracked.
pub const MAX_SOURCES: usize = 16;
/// Largest UDP datagram read.
pub const MAX_DATAGRAM: usize = 65_536;

const IFLAG_SIGNED: u8 = 0x01;

/// Where the link goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MavAddress {
    /// Bind here; reply to the sender of the last valid frame.
    UdpIn(SocketAddr),
    /// Send there from an ephemeral port; receive the replies.
    UdpOut(SocketAddr),
    /// A serial port at this baud rate (8N1).
    Serial { path: String, baud: u32 },
}

impl MavAddress {
    /// Parses `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:PATH:BAUD`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = |detail: &str| Err(DriverError::invalid(s, "address", detail));
        let resolve = |hp: &str| -> Result<SocketAddr> {
            hp.to_socket_addrs()
                .map_err(|e| DriverError::invalid(s, "address", format!("`{hp}`: {e}")))?
                .next()
                .ok_or_else(|| {
                    DriverError::invalid(s, "address", format!("`{hp}` resolves to nothing"))
                })
        };
        if let Some(hp) = s.strip_prefix("udpin:") {
            Ok(Self::UdpIn(resolve(hp)?))
        } else if let Some(hp) = s.strip_prefix("udpout:") {
            Ok(Self::UdpOut(resolve(hp)?))
        } else if let Some(rest) = s.strip_prefix("serial:") {
            let Some((path, baud)) = rest.rsplit_once(':') else {
                return bad("expected serial:PATH:BAUD");
            };
            match baud.parse::<u32>() {
                Ok(b) if b > 0 && !path.is_empty() => Ok(Self::Serial {
                    path: path.to_string(),
                    baud: b,
                }),
                _ => bad("expected serial:PATH:BAUD with a positive integer baud rate"),
            }
        } else {
            bad("expected udpin:HOST:PORT, udpout:HOST:PORT or serial:PATH:BAUD")
        }
    }
}

/// Parameters of a MAVLink link.
#[derive(Clone, Debug, PartialEq)]
pub struct MavConfig {
    /// `udpin:0.0.0.0:14550`, `udpout:127.0.0.1:14580`, `serial:/dev/ttyTHS1:921600`.
    pub address: String,
    /// Longest wait of one poll (1 ms ..= 1 s).
    pub read_timeout: Duration,
    /// No valid frame for this long is a link loss.
    pub silence_timeout: Duration,
    /// Our system id in frames we send (the vehicle's: a companion computer uses the
    /// autopilot's system id).
    pub system_id: u8,
    /// Our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
}

impl MavConfig {
    /// Read timeout 10 ms, silence 500 ms, system 1, component 191.
    pub fn new(address: impl Into<String>) -> Self {
        Self {
            address: address.into(),
            read_timeout: Duration::from_millis(10),
            silence_timeout: Duration::from_millis(500),
            system_id: 1,
            component_id: 191,
        }
    }
}

/// Counters of one MAVLink link. In `link`: `frames_ok` accepted frames, `bad_crc`,
/// `framing_errors` (= truncated + unsupported flags + parse errors), `bytes_skipped`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct MavStats {
    pub link: DriverStats,
    /// Accepted MAVLink 1 frames.
    pub v1_frames: u64,
    /// Accepted signed frames (signature not checked).
    pub signed_frames: u64,
    /// Candidates with a message id the common dialect does not know.
    pub unknown_messages: u64,
    /// Candidates cut by the end of a datagram.
    pub truncated: u64,
    /// MAVLink 2 candidates with incompatibility flags other than signing.
    pub bad_flags: u64,
    /// Frames with a good CRC whose payload did not parse.
    pub parse_errors: u64,
    /// Frames missing from a sender's sequence numbers.
    pub seq_lost: u64,
    /// Frames dropped because their number repeated the last one.
    pub duplicates: u64,
    /// Frames dropped because their number was older than the last one.
    pub out_of_order: u64,
    /// Sequence restarts accepted (three older numbers in a row).
    pub seq_resets: u64,
    /// Frames from senders beyond the first [`MAX_SOURCES`] (not sequence-checked).
    pub untracked: u64,
    /// Datagrams received (UDP).
    pub datagrams: u64,
    /// Frames sent.
    pub sent: u64,
    /// Sends that failed or had no peer yet.
    pub send_failures: u64,
    /// Receive errors other than timeouts (none are expected on the unconnected UDP
    /// sockets used here; each one costs a read timeout, so a persistent error cannot
    /// make the poll loop spin).
    pub socket_errors: u64,
}

/// One accepted frame.
#[derive(Clone, Debug, PartialEq)]
pub struct MavIn {
    pub header: MavHeader,
    pub version: MavlinkVersion,
    pub msg: MavMessage,
    /// `CLOCK_MONOTONIC` ns when the datagram or chunk holding it was read (0 when
    /// decoded from bytes handed to [`MavDecoder::push`] directly).
    pub arrival_ns: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Parse {
    Incomplete,
    Garbage(usize),
    Frame(usize, MavlinkVersion),
    BadCrc,
    Unknown,
    BadFlags,
}

fn parse(b: &[u8]) -> Parse {
    let Some(&first) = b.first() else {
        return Parse::Incomplete;
    };
    if first != STX_V1 && first != STX_V2 {
        let n = b.iter().position(|&x| x == STX_V1 || x == STX_V2);
        return Parse::Garbage(n.unwrap_or(b.len()));
    }
    let Some(&len) = b.get(1) else {
        return Parse::Incomplete;
    };
    let len = usize::from(len);
    let (version, header, sig) = if first == STX_V2 {
        let Some(&flags) = b.get(2) else {
            return Parse::Incomplete;
        };
        if flags & !IFLAG_SIGNED != 0 {
            return Parse::BadFlags;
        }
        let sig = if flags & IFLAG_SIGNED != 0 { 13 } else { 0 };
        (MavlinkVersion::V2, 10, sig)
    } else {
        (MavlinkVersion::V1, 6, 0)
    };
    let total = header + len + 2 + sig;
    let Some(frame) = b.get(..total) else {
        return Parse::Incomplete;
    };
    let id = match version {
        MavlinkVersion::V1 => u32::from(frame[5]),
        MavlinkVersion::V2 => u32::from_le_bytes([frame[7], frame[8], frame[9], 0]),
    };
    let crc_at = header + len;
    let want = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
    let got = mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(id));
    if got != want {
        // extra_crc is 0 for ids the dialect lacks: tell those apart from corruption
        return if MavMessage::default_message_from_id(id).is_none() {
            Parse::Unknown
        } else {
            Parse::BadCrc
        };
    }
    Parse::Frame(total, version)
}

#[derive(Clone, Copy, Debug, Default)]
struct Source {
    system: u8,
    component: u8,
    last: u8,
    older_in_a_row: u8,
}

/// Streaming MAVLink scanner with counters (see the module doc). Bounded: a buffer of
/// two maximal frames and a table of [`MAX_SOURCES`] senders.
#[derive(Clone, Debug)]
pub struct MavDecoder {
    buf: [u8; 2 * MAX_FRAME],
    n: usize,
    sources: [Source; MAX_SOURCES],
    n_sources: usize,
    pub stats: MavStats,
}

impl Default for MavDecoder {
    fn default() -> Self {
        Self {
            buf: [0; 2 * MAX_FRAME],
            n: 0,
            sources: [Source::default(); MAX_SOURCES],
            n_sources: 0,
            stats: MavStats::default(),
        }
    }
}

impl MavDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    fn consume(&mut self, k: usize) {
        let k = k.min(self.n);
        self.buf.copy_within(k..self.n, 0);
        self.n -= k;
    }

    fn reject(&mut self) {
        self.stats.link.bytes_skipped += 1;
        self.consume(1);
    }

    /// Sequence check; true to deliver.
    fn sequence_ok(&mut self, system: u8, component: u8, seq: u8) -> bool {
        let found = self.sources[..self.n_sources]
            .iter()
            .position(|s| s.system == system && s.component == component);
        let i = match found {
            Some(i) => i,
            None if self.n_sources < MAX_SOURCES => {
                self.sources[self.n_sources] = Source {
                    system,
                    component,
                    last: seq,
                    older_in_a_row: 0,
                };
                self.n_sources += 1;
                return true;
            }
            None => {
                self.stats.untracked += 1;
                return true;
            }
        };
        let s = &mut self.sources[i];
        let d = seq.wrapping_sub(s.last);
        if d == 0 {
            self.stats.duplicates += 1;
            return false;
        }
        if d >= 128 {
            s.older_in_a_row += 1;
            if s.older_in_a_row < 3 {
                self.stats.out_of_order += 1;
                return false;
            }
            self.stats.seq_resets += 1;
        } else {
            self.stats.seq_lost += u64::from(d - 1);
        }
        s.last = seq;
        s.older_in_a_row = 0;
        true
    }

    fn deliver(
        &mut self,
        len: usize,
        version: MavlinkVersion,
        arrival_ns: u64,
        on: &mut impl FnMut(MavIn),
    ) {
        let f = &self.buf[..len];
        let (seq, system, component, id, payload) = match version {
            MavlinkVersion::V1 => (
                f[2],
                f[3],
                f[4],
                u32::from(f[5]),
                &f[6..6 + usize::from(f[1])],
            ),
            MavlinkVersion::V2 => (
                f[4],
                f[5],
                f[6],
                u32::from_le_bytes([f[7], f[8], f[9], 0]),
                &f[10..10 + usize::from(f[1])],
            ),
        };
        let signed = version == MavlinkVersion::V2 && f[2] & IFLAG_SIGNED != 0;
        match MavMessage::parse(version, id, payload) {
            Ok(msg) => {
                self.consume(len);
                self.stats.link.frames_ok += 1;
                self.stats.v1_frames += u64::from(version == MavlinkVersion::V1);
                self.stats.signed_frames += u64::from(signed);
                if self.sequence_ok(system, component, seq) {
                    on(MavIn {
                        header: MavHeader {
                            system_id: u32::from(system),
                            component_id: component,
                            sequence: seq,
                        },
                        version,
                        msg,
                        arrival_ns,
                    });
                }
            }
            Err(_) => {
                self.stats.parse_errors += 1;
                self.stats.link.framing_errors += 1;
                self.reject();
            }
        }
    }

    fn scan(&mut self, arrival_ns: u64, on: &mut impl FnMut(MavIn)) {
        loop {
            match parse(&self.buf[..self.n]) {
                Parse::Incomplete => {
                    if self.n == self.buf.len() {
                        // cannot happen (a frame fits twice); stay live
                        self.reject();
                        continue;
                    }
                    return;
                }
                Parse::Garbage(k) => {
                    self.stats.link.bytes_skipped += k as u64;
                    self.consume(k);
                }
                Parse::Frame(len, v) => self.deliver(len, v, arrival_ns, on),
                Parse::BadCrc => {
                    self.stats.link.bad_crc += 1;
                    self.reject();
                }
                Parse::Unknown => {
                    self.stats.unknown_messages += 1;
                    self.reject();
                }
                Parse::BadFlags => {
                    self.stats.bad_flags += 1;
                    self.stats.link.framing_errors += 1;
                    self.reject();
                }
            }
        }
    }

    /// Feeds stream bytes (serial); calls `on` for every accepted frame, in order.
    pub fn push(&mut self, mut bytes: &[u8], arrival_ns: u64, mut on: impl FnMut(MavIn)) {
        self.stats.link.bytes += bytes.len() as u64;
        while !bytes.is_empty() {
            let take = bytes.len().min(self.buf.len() - self.n);
            self.buf[self.n..self.n + take].copy_from_slice(&bytes[..take]);
            self.n += take;
            bytes = &bytes[take..];
            self.scan(arrival_ns, &mut on);
        }
    }

    /// Feeds one whole datagram: frames do not continue into the next one, so a
    /// candidate cut by its end is truncated and scanned past.
    pub fn push_datagram(&mut self, bytes: &[u8], arrival_ns: u64, mut on: impl FnMut(MavIn)) {
        self.stats.datagrams += 1;
        self.push(bytes, arrival_ns, &mut on);
        while self.n > 0 {
            // what is left is an incomplete candidate (or the tail after one)
            if matches!(parse(&self.buf[..self.n]), Parse::Incomplete) {
                self.stats.truncated += 1;
                self.stats.link.framing_errors += 1;
                self.reject();
            }
            self.scan(arrival_ns, &mut on);
        }
    }
}

enum Transport {
    Udp {
        sock: UdpSocket,
        peer: Option<SocketAddr>,
        fixed_peer: bool,
        buf: Box<[u8]>,
    },
    Serial {
        reader: Box<SerialReader>,
        writer: SerialWriter,
    },
}

/// What one [`MavLink::poll`] saw.
#[derive(Clone, Debug, PartialEq)]
pub enum MavPoll {
    /// Bytes arrived; `frames` were delivered.
    Data { frames: usize },
    /// Nothing within the read timeout.
    Idle { silent_for_ns: u64 },
    /// No valid frame for the silence timeout, or the serial device hung up.
    LinkLost(String),
    /// The serial device is closed, waiting for a reopen.
    Down,
    /// The serial device was reopened.
    Reopened,
}

/// An open MAVLink link (see the module doc).
pub struct MavLink {
    cfg: MavConfig,
    transport: Transport,
    decoder: MavDecoder,
    last_valid_ns: u64,
    silent: bool,
    seq_out: u8,
    out: Vec<u8>,
}

impl MavLink {
    /// Opens the address of `cfg`. Errors name the address: unparsable, in use,
    /// device missing, permission denied.
    pub fn open(cfg: MavConfig) -> Result<Self> {
        let ms = cfg.read_timeout.as_secs_f64() * 1e3;
        if !(1.0..=1000.0).contains(&ms) {
            return Err(DriverError::invalid(
                &cfg.address,
                "read_timeout",
                "must be 1 ms ..= 1 s",
            ));
        }
        if cfg.silence_timeout < cfg.read_timeout {
            return Err(DriverError::invalid(
                &cfg.address,
                "silence_timeout",
                "must be at least read_timeout",
            ));
        }
        let transport = match MavAddress::parse(&cfg.address)? {
            MavAddress::UdpIn(a) => Transport::Udp {
                sock: bind(&cfg.address, a, cfg.read_timeout)?,
                peer: None,
                fixed_peer: false,
                buf: vec![0; MAX_DATAGRAM].into_boxed_slice(),
            },
            MavAddress::UdpOut(a) => {
                let local: SocketAddr = if a.is_ipv4() {
                    "0.0.0.0:0".parse().unwrap_or(a)
                } else {
                    "[::]:0".parse().unwrap_or(a)
                };
                Transport::Udp {
                    sock: bind(&cfg.address, local, cfg.read_timeout)?,
                    peer: Some(a),
                    fixed_peer: true,
                    buf: vec![0; MAX_DATAGRAM].into_boxed_slice(),
                }
            }
            MavAddress::Serial { path, baud } => {
                let sc = SerialConfig {
                    read_timeout: cfg.read_timeout,
                    silence_timeout: cfg.silence_timeout,
                    reopen: ReopenPolicy::Every(Duration::from_millis(500)),
                    ..SerialConfig::new(path, baud)
                };
                let (reader, writer) = SerialLink::open(sc)?.split();
                Transport::Serial {
                    reader: Box::new(reader),
                    writer,
                }
            }
        };
        let mut decoder = MavDecoder::new();
        decoder.stats.link.link_up = true;
        Ok(Self {
            cfg,
            transport,
            decoder,
            last_valid_ns: monotonic_ns(),
            silent: false,
            seq_out: 0,
            out: Vec::with_capacity(MAX_FRAME),
        })
    }

    pub fn address(&self) -> &str {
        &self.cfg.address
    }

    pub fn config(&self) -> &MavConfig {
        &self.cfg
    }

    /// The bound UDP address (tests bind port 0 and read the port here).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { sock, .. } => sock.local_addr().ok(),
            Transport::Serial { .. } => None,
        }
    }

    /// Where frames are sent (`udpin`: the sender of the last valid frame).
    pub fn peer(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { peer, .. } => *peer,
            Transport::Serial { .. } => None,
        }
    }

    pub fn stats(&self) -> MavStats {
        let mut s = self.decoder.stats;
        if let Transport::Serial { reader, .. } = &self.transport {
            let ss = reader.stats().link;
            s.link.timeouts = ss.timeouts;
            s.link.reopens = ss.reopens;
            s.link.reopen_failures = ss.reopen_failures;
        }
        s
    }

    /// Waits at most the read timeout for one datagram (or serial chunk) and calls
    /// `on` for every frame it held. Never panics; errors of the socket are reported
    /// as link loss only for the serial transport (UDP has no connection to lose).
    pub fn poll(&mut self, mut on: impl FnMut(&MavIn)) -> MavPoll {
        let mut frames = 0usize;
        let mut got_valid = false;
        let decoder = &mut self.decoder;
        let mut deliver = |m: MavIn| {
            frames += 1;
            got_valid = true;
            on(&m);
        };
        let outcome = match &mut self.transport {
            Transport::Udp {
                sock,
                peer,
                fixed_peer,
                buf,
            } => match sock.recv_from(buf) {
                Ok((n, from)) => {
                    let now = monotonic_ns();
                    let before = decoder.stats.link.frames_ok;
                    decoder.push_datagram(&buf[..n], now, &mut deliver);
                    if !*fixed_peer && decoder.stats.link.frames_ok > before {
                        *peer = Some(from);
                    }
                    None
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    decoder.stats.link.timeouts += 1;
                    Some(MavPoll::Idle { silent_for_ns: 0 })
                }
                Err(_) => {
                    // returned at once: wait like a timeout instead of spinning
                    decoder.stats.socket_errors += 1;
                    std::thread::sleep(self.cfg.read_timeout);
                    Some(MavPoll::Idle { silent_for_ns: 0 })
                }
            },
            Transport::Serial { reader, .. } => match reader.read() {
                ReadEvent::Data(c) => {
                    decoder.push(c.bytes(), c.arrival_ns, &mut deliver);
                    None
                }
                ReadEvent::Idle { .. }
                | ReadEvent::LinkLost(crate::serial::LostCause::Silence { .. }) => {
                    decoder.stats.link.timeouts += 1;
                    Some(MavPoll::Idle { silent_for_ns: 0 })
                }
                ReadEvent::LinkLost(crate::serial::LostCause::HangUp(why)) => {
                    if !self.silent {
                        decoder.stats.link.link_lost += 1;
                    }
                    self.silent = true;
                    decoder.stats.link.link_up = false;
                    return MavPoll::LinkLost(format!("{}: {why}", self.cfg.address));
                }
                ReadEvent::Down { .. } => return MavPoll::Down,
                ReadEvent::Reopened => {
                    self.last_valid_ns = monotonic_ns();
                    return MavPoll::Reopened;
                }
            },
        };
        let now = monotonic_ns();
        if got_valid {
            self.decoder.stats.link.arrival(now, self.last_valid_ns);
            self.decoder.stats.link.link_up = true;
            self.last_valid_ns = now;
            self.silent = false;
        }
        let silent_for_ns = now.saturating_sub(self.last_valid_ns);
        if !self.silent && silent_for_ns >= self.cfg.silence_timeout.as_nanos() as u64 {
            self.silent = true;
            let s = &mut self.decoder.stats.link;
            s.link_lost += 1;
            s.link_up = false;
            s.longest_silence_ns = s.longest_silence_ns.max(silent_for_ns);
            return MavPoll::LinkLost(format!(
                "{}: no valid MAVLink frame for {} ms",
                self.cfg.address,
                silent_for_ns / 1_000_000
            ));
        }
        match outcome {
            Some(MavPoll::Idle { .. }) => MavPoll::Idle { silent_for_ns },
            Some(other) => other,
            None => MavPoll::Data { frames },
        }
    }

    /// Sends one message as MAVLink 2 with our system/component id and the next
    /// sequence number.
    pub fn send(&mut self, msg: &MavMessage) -> Result<()> {
        let header = MavHeader {
            system_id: u32::from(self.cfg.system_id),
            component_id: self.cfg.component_id,
            sequence: self.seq_out,
        };
        self.out.clear();
        if let Err(e) = mavlink::write_v2_msg(&mut self.out, header, msg) {
            self.decoder.stats.send_failures += 1;
            return Err(DriverError::new(
                &self.cfg.address,
                ErrorKind::Io {
                    op: "encode",
                    source: std::io::Error::other(e.to_string()),
                },
            ));
        }
        let r = match &mut self.transport {
            Transport::Udp { sock, peer, .. } => match peer {
                Some(p) => sock
                    .send_to(&self.out, *p)
                    .map(|_| ())
                    .map_err(|e| DriverError::from_io(&self.cfg.address, "send", e)),
                None => Err(DriverError::new(
                    &self.cfg.address,
                    ErrorKind::LinkLost("no peer yet: nothing received on this udpin port".into()),
                )),
            },
            Transport::Serial { writer, .. } => writer.write(&self.out),
        };
        match r {
            Ok(()) => {
                self.seq_out = self.seq_out.wrapping_add(1);
                self.decoder.stats.sent += 1;
                Ok(())
            }
            Err(e) => {
                self.decoder.stats.send_failures += 1;
                Err(e)
            }
        }
    }
}

fn bind(address: &str, a: SocketAddr, timeout: Duration) -> Result<UdpSocket> {
    let sock = UdpSocket::bind(a).map_err(|e| DriverError::from_io(address, "bind", e))?;
    sock.set_read_timeout(Some(timeout))
        .map_err(|e| DriverError::from_io(address, "set_read_timeout", e))?;
    Ok(sock)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};
    use proptest::prelude::*;

    fn heartbeat(seq: u8) -> Vec<u8> {
        let mut b = Vec::new();
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        mavlink::write_v2_msg(&mut b, h, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::DEFAULT)).unwrap();
        b
    }

    fn decode(d: &mut MavDecoder, bytes: &[u8]) -> Vec<MavIn> {
        let mut v = Vec::new();
        d.push_datagram(bytes, 0, |m| v.push(m));
        v
    }

    #[test]
    fn addresses() {
        assert_eq!(
            MavAddress::parse("udpin:127.0.0.1:14550").unwrap(),
            MavAddress::UdpIn("127.0.0.1:14550".parse().unwrap())
        );
        assert_eq!(
            MavAddress::parse("serial:/dev/ttyTHS1:921600").unwrap(),
            MavAddress::Serial {
                path: "/dev/ttyTHS1".into(),
                baud: 921_600
            }
        );
        for bad in [
            "tcp:1.2.3.4:5",
            "udpin:nohost",
            "serial:/dev/ttyS0",
            "serial:/dev/ttyS0:0",
            "udpout:1.2.3.4:99999",
        ] {
            let e = MavAddress::parse(bad).unwrap_err();
            assert!(e.to_string().starts_with(bad), "{e}");
            assert!(matches!(
                e.kind,
                ErrorKind::InvalidParam {
                    param: "address",
                    ..
                }
            ));
        }
    }

    #[test]
    fn sequence_restart_is_accepted_after_three_older_numbers() {
        let mut d = MavDecoder::new();
        assert_eq!(decode(&mut d, &heartbeat(200)).len(), 1);
        // 150 is 50 behind 200 (numbers wrap at 256: 200 → 10 would be 66 ahead)
        assert_eq!(decode(&mut d, &heartbeat(150)).len(), 0);
        assert_eq!(decode(&mut d, &heartbeat(151)).len(), 0);
        assert_eq!(
            decode(&mut d, &heartbeat(152)).len(),
            1,
            "the sender restarted"
        );
        assert_eq!(decode(&mut d, &heartbeat(153)).len(), 1);
        let s = d.stats;
        assert_eq!(
            (s.out_of_order, s.seq_resets, s.seq_lost, s.link.frames_ok),
            (2, 1, 0, 5)
        );
    }

    #[test]
    fn signed_frames_and_unknown_flags() {
        let mut f = heartbeat(0);
        f[2] |= IFLAG_SIGNED;
        let crc_at = f.len() - 2;
        let crc = mavlink::calculate_crc(&f[1..crc_at], MavMessage::extra_crc(0));
        f[crc_at..].copy_from_slice(&crc.to_le_bytes());
        f.extend([0x01; 13]); // link id, timestamp, signature (not checked)
        let mut d = MavDecoder::new();
        assert_eq!(decode(&mut d, &f).len(), 1);
        assert_eq!(d.stats.signed_frames, 1);
        let mut g = heartbeat(1);
        g[2] = 0x04;
        assert!(decode(&mut d, &g).is_empty());
        assert_eq!((d.stats.bad_flags, d.stats.link.framing_errors), (1, 1));
    }

    #[test]
    fn a_stream_frame_may_span_pushes() {
        let f = heartbeat(9);
        let mut d = MavDecoder::new();
        let mut n = 0;
        for b in &f {
            d.push(std::slice::from_ref(b), 0, |_| n += 1);
        }
        assert_eq!(n, 1);
        assert_eq!(d.stats.truncated, 0);
    }

    proptest! {
        #[test]
        fn garbage_never_panics_and_a_frame_after_it_is_found(
            pre in proptest::collection::vec(any::<u8>(), 0..600),
            seq in any::<u8>(),
            stream in any::<bool>(),
        ) {
            let mut d = MavDecoder::new();
            let f = heartbeat(seq);
            let mut bytes = pre.clone();
            bytes.extend_from_slice(&f);
            let mut got = Vec::new();
            if stream {
                // a false marker in the garbage may claim a frame longer than what
                // follows: the stream waits for up to one maximal frame of bytes
                bytes.extend_from_slice(&[0u8; MAX_FRAME]);
                for c in bytes.chunks(61) {
                    d.push(c, 0, |m| got.push(m));
                }
            } else {
                d.push_datagram(&bytes, 0, |m| got.push(m));
                prop_assert_eq!(d.n, 0, "a datagram leaves nothing behind");
            }
            prop_assert!(d.n <= 2 * MAX_FRAME);
            // a false frame in random bytes needs a matching CRC; the real one is last
            prop_assert!(got.last().is_some_and(|m| m.header.sequence == seq
                && matches!(m.msg, MavMessage::HEARTBEAT(_))));
        }
    }
}
