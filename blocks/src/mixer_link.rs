//! The mixer link (3.2.4 "bidirectional UART", 3.4.3-3.4.5): the serial codec between
//! the high-level board and the mid-level mixer, and blocks `link_encode` /
//! `link_decode` over [`SerialFrame`]. The thesis gives no format; this one is ours.
//!
//! **Down** (high level -> mixer): the cyber-pilot's set-points, already converted into
//! RC time intervals by `rc_encoding` ("to decrease the computational effort of the
//! mixer"). **Up** (mixer -> high level): the pilot's RC input and telemetry (battery
//! voltage, flight mode, mixer failsafe/buzzer, the flight controller's attitude).
//!
//! **Frame** (length-based framing, all multi-byte fields little-endian):
//!
//! | byte | content |
//! |---|---|
//! | 0, 1 | sync `0xA5 0x5A` |
//! | 2 | message type |
//! | 3 | payload length `L` (0..=57) |
//! | 4 | `!L` (bitwise complement: a corrupted length is caught before the CRC) |
//! | 5 .. 5+L | payload |
//! | 5+L, 6+L | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0; `crc::CRC_16_IBM_3740`) over bytes 2 .. 5+L, little-endian |
//!
//! A frame is 7 + L ≤ 64 bytes, one [`SerialFrame`] holds one or more whole frames.
//!
//! **Payloads:**
//! * `0x01` set-points and `0x02` RC input: `seq` u8, `flags` u8 (bit 0 failsafe),
//!   then `n` channels as u16 µs (`n = (L − 2) / 2`, 1..=16, so L even in 4..=34).
//! * `0x03` telemetry (L = 10): `seq` u8, `flags` u8 (bit 0 autonomous, bit 1 mission,
//!   bit 2 mixer failsafe, bit 3 buzzer), battery u16 mV, roll, pitch, yaw i16 in
//!   1e-4 rad (±3.2767 rad; yaw wrapped to [−π, π) first; values clamped).
//!
//! **Decoder** ([`LinkDecoder`], arbitrary chunks): bytes before a `0xA5` are skipped;
//! a candidate with a wrong second sync byte, an unknown type, a length that fails its
//! complement or does not fit its type, or a wrong CRC is rejected (`type_errors`,
//! `length_errors`, `crc_errors`, `bad_frames`, `resyncs`) by dropping only its first
//! byte and searching again from the next `0xA5`, so a real frame overlapping a
//! corrupted one is still found. Every single-bit error in a frame is detected: in the
//! sync bytes the frame is not recognised, in the length the complement fails, anywhere
//! else the CRC (Hamming distance ≥ 4 at these lengths). A gap in the per-type
//! sequence numbers is counted in `frame_lost`. Nothing panics on any input.
//!
//! Blocks:
//! * `link_encode`: optional inputs `setpoints`, `rc_input` ([`RcChannels`]) and
//!   `telemetry` ([`MixerTelemetry`]); output `frame`. Each input is sent only when it
//!   is *fresh* (published since the previous release), so that a silent cyber-pilot
//!   makes a silent link and the mixer's timeout sees it. Frames that do not fit in the
//!   64 bytes of this release are dropped and counted; telemetry with a non-finite value
//!   is not sent and is counted.
//! * `link_decode`: input `frame`; outputs `setpoints`, `rc_input`, `telemetry` (each
//!   published only in a release where such a frame was received, so that downstream
//!   timeouts work) and `status` ([`LinkStats`]).

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{FlightMode, Health, LinkStats, MixerTelemetry, RcChannels, SerialFrame};
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, In, Io, Out, Params, RateSpec};

/// First sync byte.
pub const SYNC0: u8 = 0xA5;
/// Second sync byte.
pub const SYNC1: u8 = 0x5A;
/// Sync, type, length, complement.
pub const HEADER_LEN: usize = 5;
/// Bytes of the CRC.
pub const CRC_LEN: usize = 2;
/// Largest frame (one SerialFrame).
pub const MAX_FRAME: usize = 64;
/// Largest payload.
pub const MAX_PAYLOAD: usize = MAX_FRAME - HEADER_LEN - CRC_LEN;
/// Message type: set-points down.
pub const TYPE_SETPOINTS: u8 = 0x01;
/// Message type: the pilot's RC input up.
pub const TYPE_RC_INPUT: u8 = 0x02;
/// Message type: telemetry up.
pub const TYPE_TELEMETRY: u8 = 0x03;
/// Telemetry payload length.
pub const TELEMETRY_LEN: usize = 10;
/// Angle resolution of the telemetry, rad per LSB.
pub const ANGLE_LSB: f64 = 1e-4;

static CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// One message of the link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LinkMessage {
    Setpoints { seq: u8, rc: RcChannels },
    RcInput { seq: u8, rc: RcChannels },
    Telemetry { seq: u8, t: MixerTelemetry },
}

impl LinkMessage {
    pub fn kind(&self) -> u8 {
        match self {
            Self::Setpoints { .. } => TYPE_SETPOINTS,
            Self::RcInput { .. } => TYPE_RC_INPUT,
            Self::Telemetry { .. } => TYPE_TELEMETRY,
        }
    }

    pub fn seq(&self) -> u8 {
        match self {
            Self::Setpoints { seq, .. }
            | Self::RcInput { seq, .. }
            | Self::Telemetry { seq, .. } => *seq,
        }
    }
}

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// A telemetry value is NaN or infinite.
    NonFinite,
    /// `out` is too small for the frame.
    NoRoom,
}

fn angle_to_i16(a: f64) -> i16 {
    (a / ANGLE_LSB)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

fn channels_payload(seq: u8, rc: &RcChannels, p: &mut [u8; MAX_PAYLOAD]) -> usize {
    let n = usize::from(rc.count).clamp(1, 16);
    p[0] = seq;
    p[1] = u8::from(rc.failsafe);
    for (i, v) in rc.us[..n].iter().enumerate() {
        let b = v.to_le_bytes();
        p[2 + 2 * i] = b[0];
        p[3 + 2 * i] = b[1];
    }
    2 + 2 * n
}

/// Encodes one message into `out`; returns the frame length.
pub fn encode(msg: &LinkMessage, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut p = [0u8; MAX_PAYLOAD];
    let len = match msg {
        LinkMessage::Setpoints { seq, rc } | LinkMessage::RcInput { seq, rc } => {
            channels_payload(*seq, rc, &mut p)
        }
        LinkMessage::Telemetry { seq, t } => {
            let vals = [t.battery_v, t.roll, t.pitch, t.yaw];
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(EncodeError::NonFinite);
            }
            p[0] = *seq;
            p[1] = u8::from(t.mode.autonomous)
                | u8::from(t.mode.mission) << 1
                | u8::from(t.mixer_failsafe) << 2
                | u8::from(t.buzzer) << 3;
            let mv = (t.battery_v * 1000.0).round().clamp(0.0, 65535.0) as u16;
            p[2..4].copy_from_slice(&mv.to_le_bytes());
            p[4..6].copy_from_slice(&angle_to_i16(t.roll).to_le_bytes());
            p[6..8].copy_from_slice(&angle_to_i16(t.pitch).to_le_bytes());
            p[8..10].copy_from_slice(&angle_to_i16(wrap_pi(t.yaw)).to_le_bytes());
            TELEMETRY_LEN
        }
    };
    let total = HEADER_LEN + len + CRC_LEN;
    let Some(out) = out.get_mut(..total) else {
        return Err(EncodeError::NoRoom);
    };
    out[0] = SYNC0;
    out[1] = SYNC1;
    out[2] = msg.kind();
    out[3] = len as u8;
    out[4] = !(len as u8);
    out[HEADER_LEN..HEADER_LEN + len].copy_from_slice(&p[..len]);
    let crc = crc16(&out[2..HEADER_LEN + len]);
    out[HEADER_LEN + len..].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Whether `len` is a valid payload length for message type `kind`; `None` for an
/// unknown type.
fn length_ok(kind: u8, len: usize) -> Option<bool> {
    match kind {
        TYPE_SETPOINTS | TYPE_RC_INPUT => Some(len.is_multiple_of(2) && (4..=34).contains(&len)),
        TYPE_TELEMETRY => Some(len == TELEMETRY_LEN),
        _ => None,
    }
}

fn decode_payload(kind: u8, p: &[u8]) -> Option<LinkMessage> {
    let u16_at = |i: usize| Some(u16::from_le_bytes([*p.get(i)?, *p.get(i + 1)?]));
    let seq = *p.first()?;
    let flags = *p.get(1)?;
    match kind {
        TYPE_SETPOINTS | TYPE_RC_INPUT => {
            let n = (p.len().checked_sub(2)? / 2).min(16);
            let mut rc = RcChannels {
                count: n as u8,
                failsafe: flags & 1 != 0,
                ..RcChannels::default()
            };
            for i in 0..n {
                rc.us[i] = u16_at(2 + 2 * i)?;
            }
            Some(if kind == TYPE_SETPOINTS {
                LinkMessage::Setpoints { seq, rc }
            } else {
                LinkMessage::RcInput { seq, rc }
            })
        }
        TYPE_TELEMETRY => {
            let ang = |i: usize| u16_at(i).map(|v| f64::from(v as i16) * ANGLE_LSB);
            Some(LinkMessage::Telemetry {
                seq,
                t: MixerTelemetry {
                    battery_v: f64::from(u16_at(2)?) / 1000.0,
                    mode: FlightMode {
                        autonomous: flags & 1 != 0,
                        mission: flags & 2 != 0,
                    },
                    mixer_failsafe: flags & 4 != 0,
                    buzzer: flags & 8 != 0,
                    roll: ang(4)?,
                    pitch: ang(6)?,
                    yaw: ang(8)?,
                },
            })
        }
        _ => None,
    }
}

/// The outcome of parsing the start of a buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Parse {
    Incomplete,
    Frame(LinkMessage, usize),
    Garbage(usize),
    BadType,
    BadLength,
    BadCrc,
}

fn parse(b: &[u8]) -> Parse {
    let Some(&first) = b.first() else {
        return Parse::Incomplete;
    };
    if first != SYNC0 {
        let n = b.iter().position(|&x| x == SYNC0).unwrap_or(b.len());
        return Parse::Garbage(n);
    }
    match b.get(1) {
        None => return Parse::Incomplete,
        Some(&s) if s != SYNC1 => return Parse::Garbage(1),
        _ => {}
    }
    let Some(&kind) = b.get(2) else {
        return Parse::Incomplete;
    };
    if length_ok(kind, 0).is_none() {
        return Parse::BadType;
    }
    let (Some(&len), Some(&inv)) = (b.get(3), b.get(4)) else {
        return Parse::Incomplete;
    };
    let len_us = usize::from(len);
    if len != !inv || len_us > MAX_PAYLOAD || length_ok(kind, len_us) != Some(true) {
        return Parse::BadLength;
    }
    let total = HEADER_LEN + len_us + CRC_LEN;
    let Some(frame) = b.get(..total) else {
        return Parse::Incomplete;
    };
    let crc = u16::from_le_bytes([frame[total - 2], frame[total - 1]]);
    if crc16(&frame[2..HEADER_LEN + len_us]) != crc {
        return Parse::BadCrc;
    }
    match decode_payload(kind, &frame[HEADER_LEN..HEADER_LEN + len_us]) {
        Some(m) => Parse::Frame(m, total),
        None => Parse::BadType,
    }
}

const BUF: usize = 2 * MAX_FRAME;

/// Streaming decoder of the mixer link.
#[derive(Clone, Debug)]
pub struct LinkDecoder {
    buf: [u8; BUF],
    n: usize,
    last_seq: [Option<u8>; 3],
    pub stats: LinkStats,
}

impl Default for LinkDecoder {
    fn default() -> Self {
        Self {
            buf: [0; BUF],
            n: 0,
            last_seq: [None; 3],
            stats: LinkStats::default(),
        }
    }
}

impl LinkDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    fn consume(&mut self, k: usize) {
        let k = k.clamp(1, self.n.max(1)).min(self.n);
        self.buf.copy_within(k..self.n, 0);
        self.n -= k;
    }

    fn reject(&mut self) {
        self.stats.bad_frames += 1;
        self.stats.resyncs += 1;
        self.stats.bytes_skipped += 1;
        self.consume(1);
    }

    fn track_seq(&mut self, m: &LinkMessage) {
        let i = usize::from(m.kind().saturating_sub(1)).min(2);
        if let Some(last) = self.last_seq[i] {
            self.stats.frame_lost += u64::from(m.seq().wrapping_sub(last).wrapping_sub(1));
        }
        self.last_seq[i] = Some(m.seq());
    }

    /// Feeds a chunk of bytes; calls `on_msg` for every message decoded, in order.
    pub fn push_bytes(&mut self, mut bytes: &[u8], mut on_msg: impl FnMut(LinkMessage)) {
        loop {
            let take = bytes.len().min(BUF - self.n);
            self.buf[self.n..self.n + take].copy_from_slice(&bytes[..take]);
            self.n += take;
            bytes = &bytes[take..];
            loop {
                match parse(&self.buf[..self.n]) {
                    Parse::Incomplete => {
                        if self.n == BUF {
                            // cannot happen (a frame is at most 64 bytes); stay live
                            self.reject();
                        }
                        break;
                    }
                    Parse::Frame(m, len) => {
                        self.consume(len);
                        self.stats.frames += 1;
                        self.track_seq(&m);
                        on_msg(m);
                    }
                    Parse::Garbage(k) => {
                        self.stats.bytes_skipped += k as u64;
                        self.consume(k);
                    }
                    Parse::BadType => {
                        self.stats.type_errors += 1;
                        self.reject();
                    }
                    Parse::BadLength => {
                        self.stats.length_errors += 1;
                        self.reject();
                    }
                    Parse::BadCrc => {
                        self.stats.crc_errors += 1;
                        self.reject();
                    }
                }
            }
            if bytes.is_empty() {
                break;
            }
        }
    }
}

const SETPOINTS_IN: In<RcChannels> = In::new(
    0,
    "setpoints",
    "Cyber-pilot set-points as RC intervals (down)",
);
const RC_INPUT_IN: In<RcChannels> = In::new(1, "rc_input", "Pilot's RC channels (up)");
const TELEMETRY_IN: In<MixerTelemetry> = In::new(2, "telemetry", "Mixer telemetry (up)");
const FRAME_OUT: Out<SerialFrame> = Out::new(0, "frame", "Link bytes");
const OVERFLOW: Counter = Counter::new(
    0,
    "overflow",
    "messages dropped because the release's 64 bytes were full",
);
const REJECTED: Counter = Counter::new(
    1,
    "rejected",
    "telemetry samples not sent because a value was not finite",
);
const ENCODE_HEALTH: Out<Health> = Out::health(1, &[OVERFLOW.spec(), REJECTED.spec()]);

pub const ENCODE_SPEC: BlockSpec = BlockSpec {
    kind: "link_encode",
    doc: "Mixer link encoder (3.2.4/3.4.3): fresh set-points, RC input and telemetry framed as \
          0xA5 0x5A | type | len | !len | payload | CRC-16/CCITT-FALSE, packed into one \
          SerialFrame per release.",
    inputs: &[SETPOINTS_IN.spec(), RC_INPUT_IN.spec(), TELEMETRY_IN.spec()],
    outputs: &[FRAME_OUT.spec(), ENCODE_HEALTH.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build: build_encode,
    portable: true,
};

/// The `link_encode` block.
#[derive(Clone, Debug, Default)]
pub struct LinkEncode {
    seq: [u8; 3],
    /// Frames dropped because this release's 64 bytes were full.
    pub overflow: u64,
    /// Telemetry samples not sent because a value was not finite.
    pub rejected: u64,
}

fn build_encode(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(LinkEncode::default()))
}

impl LinkEncode {
    /// Frames the given samples (in this order) into one `SerialFrame`.
    pub fn encode(
        &mut self,
        setpoints: Option<&RcChannels>,
        rc_input: Option<&RcChannels>,
        telemetry: Option<&MixerTelemetry>,
    ) -> SerialFrame {
        let mut f = SerialFrame::default();
        let mut used = 0usize;
        let msgs = [
            setpoints.map(|rc| LinkMessage::Setpoints {
                seq: self.seq[0],
                rc: *rc,
            }),
            rc_input.map(|rc| LinkMessage::RcInput {
                seq: self.seq[1],
                rc: *rc,
            }),
            telemetry.map(|t| LinkMessage::Telemetry {
                seq: self.seq[2],
                t: *t,
            }),
        ];
        for (i, m) in msgs.iter().enumerate() {
            let Some(m) = m else { continue };
            match encode(m, &mut f.data.0[used..]) {
                Ok(n) => {
                    used += n;
                    self.seq[i] = self.seq[i].wrapping_add(1);
                }
                Err(EncodeError::NoRoom) => self.overflow += 1,
                Err(EncodeError::NonFinite) => self.rejected += 1,
            }
        }
        f.len = used as u16;
        f
    }
}

impl Block for LinkEncode {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let s = io.fresh(SETPOINTS_IN).copied();
        let r = io.fresh(RC_INPUT_IN).copied();
        let t = io.fresh(TELEMETRY_IN).copied();
        let f = self.encode(s.as_ref(), r.as_ref(), t.as_ref());
        if f.len > 0 {
            io.write(FRAME_OUT, f);
        }
        io.count_to(OVERFLOW, self.overflow);
        io.count_to(REJECTED, self.rejected);
    }
}

const FRAME_IN: In<SerialFrame> = In::new(0, "frame", "Link bytes, any chunking").required();
const SETPOINTS_OUT: Out<RcChannels> = Out::new(0, "setpoints", "Cyber-pilot set-points, µs");
const RC_INPUT_OUT: Out<RcChannels> = Out::new(1, "rc_input", "Pilot's RC channels, µs");
const TELEMETRY_OUT: Out<MixerTelemetry> = Out::new(2, "telemetry", "Mixer telemetry");
const STATUS_OUT: Out<LinkStats> = Out::new(3, "status", "Decoder counters");
const DECODE_HEALTH: Out<Health> = Out::health(4, crate::link_health::COUNTERS);

pub const DECODE_SPEC: BlockSpec = BlockSpec {
    kind: "link_decode",
    doc: "Mixer link streaming decoder: resynchronises after corruption, counts CRC, length and \
          type errors, skipped bytes and sequence gaps; publishes each message type only when \
          received.",
    inputs: &[FRAME_IN.spec()],
    outputs: &[
        SETPOINTS_OUT.spec(),
        RC_INPUT_OUT.spec(),
        TELEMETRY_OUT.spec(),
        STATUS_OUT.spec(),
        DECODE_HEALTH.spec(),
    ],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build: build_decode,
    portable: true,
};

/// The `link_decode` block.
#[derive(Clone, Debug, Default)]
pub struct LinkDecode {
    pub decoder: LinkDecoder,
}

/// The latest message of each type decoded in one release.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Decoded {
    pub setpoints: Option<RcChannels>,
    pub rc_input: Option<RcChannels>,
    pub telemetry: Option<MixerTelemetry>,
}

fn build_decode(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(LinkDecode::default()))
}

impl LinkDecode {
    pub fn process(&mut self, frame: Option<&SerialFrame>) -> Decoded {
        let mut d = Decoded::default();
        if let Some(f) = frame {
            self.decoder.push_bytes(f.bytes(), |m| match m {
                LinkMessage::Setpoints { rc, .. } => d.setpoints = Some(rc),
                LinkMessage::RcInput { rc, .. } => d.rc_input = Some(rc),
                LinkMessage::Telemetry { t, .. } => d.telemetry = Some(t),
            });
        }
        d
    }
}

impl Block for LinkDecode {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let frame = io.fresh(FRAME_IN).copied();
        let d = self.process(frame.as_ref());
        if let Some(v) = d.setpoints {
            io.write(SETPOINTS_OUT, v);
        }
        if let Some(v) = d.rc_input {
            io.write(RC_INPUT_OUT, v);
        }
        if let Some(v) = d.telemetry {
            io.write(TELEMETRY_OUT, v);
        }
        io.write(STATUS_OUT, self.decoder.stats);
        crate::link_health::count(io, &self.decoder.stats);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rc8(v: [u16; 8]) -> RcChannels {
        let mut r = RcChannels::default();
        r.us[..8].copy_from_slice(&v);
        r
    }

    fn decode_all(d: &mut LinkDecoder, b: &[u8]) -> Vec<LinkMessage> {
        let mut v = Vec::new();
        d.push_bytes(b, |m| v.push(m));
        v
    }

    #[test]
    fn crc_check_value() {
        // the catalogue check value of CRC-16/CCITT-FALSE
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn setpoints_frame_by_hand() {
        let mut out = [0u8; 64];
        let rc = rc8([1500, 1000, 2000, 1234, 1000, 1000, 1500, 1500]);
        let n = encode(&LinkMessage::Setpoints { seq: 7, rc }, &mut out).unwrap();
        assert_eq!(n, 5 + 18 + 2);
        assert_eq!(&out[..9], &[0xA5, 0x5A, 0x01, 18, !18u8, 7, 0, 0xDC, 0x05]);
        assert_eq!(&out[11..13], &[0xD0, 0x07]); // 2000
        let crc = crc16(&out[2..23]);
        assert_eq!(&out[23..25], &crc.to_le_bytes());
        let mut d = LinkDecoder::new();
        assert_eq!(
            decode_all(&mut d, &out[..n]),
            vec![LinkMessage::Setpoints { seq: 7, rc }]
        );
    }

    #[test]
    fn telemetry_quantisation() {
        let t = MixerTelemetry {
            battery_v: 15.2374,
            mode: FlightMode {
                autonomous: true,
                mission: false,
            },
            mixer_failsafe: false,
            buzzer: true,
            roll: 0.12345,
            pitch: -0.5,
            yaw: 3.0 + 2.0 * std::f64::consts::PI,
        };
        let mut out = [0u8; 64];
        let n = encode(&LinkMessage::Telemetry { seq: 1, t }, &mut out).unwrap();
        assert_eq!(n, 17);
        assert_eq!(out[6], 0b1001);
        assert_eq!(u16::from_le_bytes([out[7], out[8]]), 15237);
        assert_eq!(i16::from_le_bytes([out[9], out[10]]), 1235); // 0.12345 rad -> 1234.5 -> 1235
        let mut d = LinkDecoder::new();
        let LinkMessage::Telemetry { t: g, .. } = decode_all(&mut d, &out[..n])[0] else {
            panic!("not telemetry");
        };
        assert!((g.battery_v - 15.237).abs() < 1e-12);
        assert!((g.roll - 0.1235).abs() < 1e-12 && (g.pitch + 0.5).abs() < 1e-12);
        assert!((g.yaw - 3.0).abs() < 1e-4, "yaw wrapped into [-pi, pi)");
        assert_eq!(g.mode, t.mode);
        assert!(g.buzzer && !g.mixer_failsafe);
        let bad = MixerTelemetry {
            roll: f64::NAN,
            ..t
        };
        assert_eq!(
            encode(&LinkMessage::Telemetry { seq: 1, t: bad }, &mut out),
            Err(EncodeError::NonFinite)
        );
        assert_eq!(
            encode(&LinkMessage::Telemetry { seq: 1, t }, &mut out[..16]),
            Err(EncodeError::NoRoom)
        );
    }

    #[test]
    fn counts_errors_and_resyncs() {
        let mut out = [0u8; 64];
        let m = LinkMessage::RcInput {
            seq: 0,
            rc: rc8([1500; 8]),
        };
        let n = encode(&m, &mut out).unwrap();
        let mut d = LinkDecoder::new();
        // garbage, corrupted CRC frame, bad length, unknown type, then a good frame
        let mut s = vec![1, 2, 3];
        let mut c = out[..n].to_vec();
        c[10] ^= 0x10;
        s.extend_from_slice(&c);
        s.extend_from_slice(&[0xA5, 0x5A, 0x01, 5, 0]);
        s.extend_from_slice(&[0xA5, 0x5A, 0x09]);
        s.extend_from_slice(&out[..n]);
        let got = decode_all(&mut d, &s);
        assert_eq!(got, vec![m]);
        let st = d.stats;
        assert_eq!((st.crc_errors, st.length_errors, st.type_errors), (1, 1, 1));
        assert_eq!((st.bad_frames, st.resyncs, st.frames), (3, 3, 1));
        assert_eq!(st.bytes_skipped as usize, 3 + n + 5 + 3);
        // the block mirrors the error counts on its health output, in release order
        let mut h = dart_framework::testing::BlockHarness::new(&DECODE_SPEC, &[], 44).unwrap();
        h.set_input(0, SerialFrame::from_bytes(&s[..3 + n]).unwrap());
        h.step();
        let health = h.written::<Health>(4).copied().unwrap();
        // garbage then the corrupted frame (all skipped): one CRC error, one resync
        assert_eq!(health.counts[..6], [1, 3 + n as u64, 1, 1, 0, 0]);
        h.set_input(0, SerialFrame::from_bytes(&s[3 + n..]).unwrap());
        h.step();
        let health = h.written::<Health>(4).copied().unwrap();
        assert_eq!(health.counts[..6], [3, st.bytes_skipped, 3, 1, 1, 1]);
        // a clean next frame changes no counter: health is not published
        let next = LinkMessage::RcInput {
            seq: 1,
            rc: rc8([1500; 8]),
        };
        let n = encode(&next, &mut out).unwrap();
        h.set_input(0, SerialFrame::from_bytes(&out[..n]).unwrap());
        h.step();
        assert!(h.written::<Health>(4).is_none());
        assert!(h.written::<RcChannels>(1).is_some());
    }

    #[test]
    fn sequence_gaps_are_counted() {
        let mut e = LinkEncode::default();
        let mut d = LinkDecode::default();
        let rc = rc8([1500; 8]);
        for i in 0..6 {
            let f = e.encode(Some(&rc), None, None);
            if i != 2 && i != 3 {
                assert_eq!(d.process(Some(&f)).setpoints, Some(rc));
            }
        }
        assert_eq!(d.decoder.stats.frame_lost, 2);
        assert_eq!(d.decoder.stats.frames, 4);
    }

    #[test]
    fn encoder_packs_and_counts_overflow() {
        let mut e = LinkEncode::default();
        let rc16 = RcChannels {
            count: 16,
            ..RcChannels::default()
        };
        let t = MixerTelemetry::default();
        // 41 + 41 > 64: rc_input dropped, telemetry (17) still fits after setpoints
        let f = e.encode(Some(&rc16), Some(&rc16), Some(&t));
        assert_eq!(f.len, 41 + 17);
        assert_eq!(e.overflow, 1);
        let d = LinkDecode::default().process(Some(&f));
        assert_eq!(d.setpoints, Some(rc16));
        assert_eq!(d.rc_input, None);
        assert_eq!(d.telemetry, Some(t));
    }

    fn channels() -> impl Strategy<Value = RcChannels> {
        (
            proptest::array::uniform16(any::<u16>()),
            1u8..=16,
            any::<bool>(),
        )
            .prop_map(|(mut us, count, failsafe)| {
                for v in us.iter_mut().skip(usize::from(count)) {
                    *v = 1500;
                }
                RcChannels {
                    us,
                    count,
                    failsafe,
                }
            })
    }

    fn message() -> impl Strategy<Value = LinkMessage> {
        let tele = (
            0.0f64..60.0,
            any::<[bool; 4]>(),
            -3.0f64..3.0,
            -1.5f64..1.5,
            -3.1f64..3.1,
        )
            .prop_map(|(b, f, roll, pitch, yaw)| MixerTelemetry {
                battery_v: (b * 1000.0).round() / 1000.0,
                mode: FlightMode {
                    autonomous: f[0],
                    mission: f[1],
                },
                mixer_failsafe: f[2],
                buzzer: f[3],
                roll: f64::from(angle_to_i16(roll)) * ANGLE_LSB,
                pitch: f64::from(angle_to_i16(pitch)) * ANGLE_LSB,
                yaw: f64::from(angle_to_i16(yaw)) * ANGLE_LSB,
            });
        prop_oneof![
            (any::<u8>(), channels()).prop_map(|(seq, rc)| LinkMessage::Setpoints { seq, rc }),
            (any::<u8>(), channels()).prop_map(|(seq, rc)| LinkMessage::RcInput { seq, rc }),
            (any::<u8>(), tele).prop_map(|(seq, t)| LinkMessage::Telemetry { seq, t }),
        ]
    }

    fn same(a: &LinkMessage, b: &LinkMessage) -> bool {
        match (a, b) {
            (LinkMessage::Telemetry { seq: s, t }, LinkMessage::Telemetry { seq: s2, t: u }) => {
                let close = |x: f64, y: f64| (x - y).abs() < 1e-9;
                s == s2
                    && close(t.battery_v, u.battery_v)
                    && close(t.roll, u.roll)
                    && close(t.pitch, u.pitch)
                    && close(t.yaw, u.yaw)
                    && t.mode == u.mode
                    && t.buzzer == u.buzzer
                    && t.mixer_failsafe == u.mixer_failsafe
            }
            _ => a == b,
        }
    }

    proptest! {
        #[test]
        fn garbage_never_panics(chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..100), 0..20)) {
            let mut d = LinkDecode::default();
            for c in &chunks {
                for piece in c.chunks(64) {
                    let f = SerialFrame::from_bytes(piece).unwrap();
                    let out = d.process(Some(&f));
                    for rc in [out.setpoints, out.rc_input].into_iter().flatten() {
                        prop_assert!((1..=16).contains(&rc.count));
                    }
                }
            }
        }

        #[test]
        fn round_trip(m in message()) {
            let mut out = [0u8; 64];
            let n = encode(&m, &mut out).unwrap();
            let mut d = LinkDecoder::new();
            let got = decode_all(&mut d, &out[..n]);
            prop_assert_eq!(got.len(), 1);
            prop_assert!(same(&got[0], &m), "{:?} != {:?}", got[0], m);
        }

        #[test]
        fn found_after_garbage(
            pre in proptest::collection::vec(any::<u8>(), 0..150),
            m in message(),
            split in 0usize..300,
        ) {
            let mut out = [0u8; 64];
            let n = encode(&m, &mut out).unwrap();
            let mut s = pre.clone();
            s.extend_from_slice(&out[..n]);
            let cut = split.min(s.len());
            let mut d = LinkDecoder::new();
            let mut got = decode_all(&mut d, &s[..cut]);
            got.extend(decode_all(&mut d, &s[cut..]));
            // a false frame in the garbage would need a valid CRC; the real one is last
            prop_assert!(got.last().is_some_and(|g| same(g, &m)));
        }

        #[test]
        fn single_bit_corruption_is_detected(m in message(), bit in 0usize..512) {
            let mut out = [0u8; 64];
            let n = encode(&m, &mut out).unwrap();
            let bit = bit % (8 * n);
            out[bit / 8] ^= 1 << (bit % 8);
            let mut d = LinkDecoder::new();
            let got = decode_all(&mut d, &out[..n]);
            prop_assert!(got.is_empty(), "accepted {:?}", got);
            prop_assert!(d.stats.bytes_skipped > 0);
        }
    }
}
