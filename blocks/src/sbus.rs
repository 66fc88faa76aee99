//! SBUS (3.4.3, Fig. 3.20) encoding and decoding, blocks `sbus_encode` and
//! `sbus_decode`.
//!
//! **Frame** (25 bytes; the thesis says 24, DESIGN.md §5 — it forgets one byte):
//!
//! | byte | content |
//! |---|---|
//! | 0 | header `0x0F` |
//! | 1..=22 | 16 channels × 11 bits, packed LSB first: bit `b` of channel `i` is bit `(11 i + b) mod 8` of byte `1 + (11 i + b) / 8` |
//! | 23 | flags: bit 0 digital ch17, bit 1 digital ch18, bit 2 frame lost, bit 3 failsafe, bits 4..7 zero |
//! | 24 | footer `0x00` |
//!
//! On the wire: 100 000 baud, 8 data bits, even parity, 2 stop bits, *inverted*
//! levels, one frame every 10 ms (fast) or 14 ms; the inversion and the UART settings
//! are the driver's / hardware's business, this module only sees bytes.
//!
//! **Scaling** (Betaflight `sbusChannelsReadRawRC`, integer arithmetic):
//! `us = 5 · raw / 8 + 880` (integer division), so 173 -> 988, 992 -> 1500,
//! 1812 -> 2012. The encoder uses the exact inverse `raw = ceil(8 · (us − 880) / 5)`:
//! for every `us` in 880..=2159 (the whole 11-bit range), `decode(encode(us)) == us`
//! exactly (proof: with `r = ceil(8d/5)`, `8d ≤ 5r < 8d + 5`, so `floor(5r/8) = d`).
//! Plain rounding of the inverse, `round(8d/5)`, would *not* be exact (2012 -> 1811
//! -> 2011), which is why the "rounded inverse" is rounded up here. Raw values are
//! lossy the other way (1639 raw steps map to 1025 µs values): `encode(decode(raw))`
//! differs from `raw` by at most 1. Inputs outside 880..=2159 µs are clamped (counted).
//!
//! **Streaming decoder** ([`SbusDecoder`]): bytes arrive in arbitrary chunks. It waits
//! for a header, collects 25 bytes and accepts the frame if byte 24 is `0x00` and the
//! flags' high nibble is zero; otherwise it counts a bad frame and a resync, drops the
//! header byte and restarts at the next `0x0F` inside the collected bytes (so a real
//! frame that overlaps a failed candidate is not lost). Bytes discarded while searching
//! are counted in `bytes_skipped`. Without the inter-frame gap (a timing property the
//! driver could add) a `0x0F … 0x00` pattern 25 bytes apart inside garbage is
//! indistinguishable from a frame: such a false frame overlapping a real one makes the
//! real one be missed; the next frame is found again. SBUS2 footers (0x04, 0x14, ...)
//! are rejected.
//!
//! Blocks:
//! * `sbus_encode` (100 Hz typical): input `rc` ([`RcChannels`], all 16 channels,
//!   latest sample resent every release), output `frame` ([`SerialFrame`], 25 bytes);
//!   `rc.failsafe` sets the failsafe flag (bit 3), as a receiver in failsafe does.
//! * `sbus_decode`: input `frame` ([`SerialFrame`], any chunk of the byte stream),
//!   outputs `rc` ([`RcChannels`], count 16) and `status` ([`LinkStats`]). Following
//!   Betaflight (SIMULATION.md), the failsafe flag sets `rc.failsafe`; the frame-lost
//!   flag is only counted. Same hold/timeout behaviour as `ppm_decode`: each good frame
//!   is published; input without a good frame republishes the last good channels; no
//!   good frame for `signal_timeout` s -> last good channels with `failsafe = true`;
//!   nothing before the first good frame.

use crate::ppm::Holder;
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{Health, LinkStats, RcChannels, SerialFrame};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

/// Bytes in one SBUS frame.
pub const FRAME_LEN: usize = 25;
/// First byte of a frame.
pub const HEADER: u8 = 0x0F;
/// Last byte of a frame.
pub const FOOTER: u8 = 0x00;
/// Flags bit 0: digital channel 17.
pub const FLAG_CH17: u8 = 0x01;
/// Flags bit 1: digital channel 18.
pub const FLAG_CH18: u8 = 0x02;
/// Flags bit 2: the receiver lost a frame.
pub const FLAG_FRAME_LOST: u8 = 0x04;
/// Flags bit 3: the receiver is in failsafe.
pub const FLAG_FAILSAFE: u8 = 0x08;
/// Channels per frame.
pub const CHANNELS: usize = 16;
/// Lowest µs value representable (raw 0).
pub const US_MIN: u16 = 880;
/// Highest µs value representable (raw 2047).
pub const US_MAX: u16 = 2159;

/// Betaflight's scaling: `us = 5 raw / 8 + 880` (integer division, raw masked to 11 bits).
pub fn raw_to_us(raw: u16) -> u16 {
    (5 * u32::from(raw & 0x7FF) / 8 + 880) as u16
}

/// Exact inverse of [`raw_to_us`] on 880..=2159 µs (clamped outside).
pub fn us_to_raw(us: u16) -> u16 {
    let d = u32::from(us.clamp(US_MIN, US_MAX) - US_MIN);
    (8 * d).div_ceil(5) as u16
}

/// One decoded SBUS frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SbusFrame {
    /// 11-bit raw channel values.
    pub raw: [u16; CHANNELS],
    pub flags: u8,
}

impl SbusFrame {
    pub fn failsafe(&self) -> bool {
        self.flags & FLAG_FAILSAFE != 0
    }
    pub fn frame_lost(&self) -> bool {
        self.flags & FLAG_FRAME_LOST != 0
    }

    /// Channels in µs (Betaflight scaling), `failsafe` from flag bit 3.
    pub fn to_rc(&self) -> RcChannels {
        let mut rc = RcChannels {
            count: CHANNELS as u8,
            failsafe: self.failsafe(),
            ..RcChannels::default()
        };
        for (u, r) in rc.us.iter_mut().zip(&self.raw) {
            *u = raw_to_us(*r);
        }
        rc
    }

    /// From µs channels; returns the frame and the number of clamped values.
    pub fn from_rc(rc: &RcChannels) -> (Self, u32) {
        let mut f = Self::default();
        let mut clamped = 0;
        for (r, u) in f.raw.iter_mut().zip(&rc.us) {
            if !(US_MIN..=US_MAX).contains(u) {
                clamped += 1;
            }
            *r = us_to_raw(*u);
        }
        if rc.failsafe {
            f.flags |= FLAG_FAILSAFE;
        }
        (f, clamped)
    }

    /// The 25 bytes of the frame.
    pub fn pack(&self) -> [u8; FRAME_LEN] {
        let mut out = [0u8; FRAME_LEN];
        out[0] = HEADER;
        let (mut acc, mut nbits, mut k) = (0u32, 0u32, 1usize);
        for r in &self.raw {
            acc |= u32::from(r & 0x7FF) << nbits;
            nbits += 11;
            while nbits >= 8 {
                if let Some(b) = out.get_mut(k) {
                    *b = acc as u8;
                }
                k += 1;
                acc >>= 8;
                nbits -= 8;
            }
        }
        out[23] = self.flags & 0x0F;
        out[24] = FOOTER;
        out
    }

    /// Parses 25 bytes; `None` unless header, footer and the flags' high nibble are right.
    pub fn parse(b: &[u8; FRAME_LEN]) -> Option<Self> {
        if b[0] != HEADER || b[24] != FOOTER || b[23] & 0xF0 != 0 {
            return None;
        }
        let mut f = Self {
            flags: b[23],
            ..Self::default()
        };
        let (mut acc, mut nbits, mut ch) = (0u32, 0u32, 0usize);
        for &byte in &b[1..23] {
            acc |= u32::from(byte) << nbits;
            nbits += 8;
            if nbits >= 11 {
                if let Some(r) = f.raw.get_mut(ch) {
                    *r = (acc & 0x7FF) as u16;
                }
                ch += 1;
                acc >>= 11;
                nbits -= 11;
            }
        }
        Some(f)
    }
}

/// Streaming SBUS decoder (see the module doc).
#[derive(Clone, Debug, Default)]
pub struct SbusDecoder {
    buf: [u8; FRAME_LEN],
    n: usize,
    pub stats: LinkStats,
}

impl SbusDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds one byte; returns a frame when it completes one.
    pub fn push(&mut self, byte: u8) -> Option<SbusFrame> {
        if self.n == 0 && byte != HEADER {
            self.stats.bytes_skipped += 1;
            return None;
        }
        if let Some(slot) = self.buf.get_mut(self.n) {
            *slot = byte;
        }
        self.n += 1;
        if self.n < FRAME_LEN {
            return None;
        }
        if let Some(f) = SbusFrame::parse(&self.buf) {
            self.n = 0;
            self.stats.frames += 1;
            self.stats.frame_lost += u64::from(f.frame_lost());
            self.stats.failsafe_frames += u64::from(f.failsafe());
            return Some(f);
        }
        self.stats.bad_frames += 1;
        self.stats.resyncs += 1;
        let next = self.buf[1..]
            .iter()
            .position(|&b| b == HEADER)
            .map_or(FRAME_LEN, |p| p + 1);
        self.stats.bytes_skipped += next as u64;
        self.buf.copy_within(next.., 0);
        self.n = FRAME_LEN - next;
        None
    }

    /// Feeds a chunk; returns the last frame completed in it.
    pub fn push_bytes(&mut self, bytes: &[u8]) -> Option<SbusFrame> {
        let mut last = None;
        for &b in bytes {
            if let Some(f) = self.push(b) {
                last = Some(f);
            }
        }
        last
    }
}

const RC_IN: In<RcChannels> = In::new(0, "rc", "Channels to send, µs").required();
const FRAME_OUT: Out<SerialFrame> = Out::new(0, "frame", "One 25-byte SBUS frame");
const CLAMPED: Counter = Counter::new(0, "clamped", "channel values clamped to 880..=2159 µs");
const ENCODE_HEALTH: Out<Health> = Out::health(1, &[CLAMPED.spec()]);

pub const ENCODE_SPEC: BlockSpec = BlockSpec {
    kind: "sbus_encode",
    doc: "SBUS encoder (3.4.3): 16 channels, us -> raw = ceil(8 (us - 880) / 5) (exact inverse of \
          Betaflight's us = 5 raw / 8 + 880), 25-byte frame 0x0F | 22 bytes | flags | 0x00; \
          rc.failsafe -> flag bit 3.",
    inputs: &[RC_IN.spec()],
    outputs: &[FRAME_OUT.spec(), ENCODE_HEALTH.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 100,
    build: build_encode,
    portable: true,
};

/// The `sbus_encode` block.
#[derive(Clone, Debug, Default)]
pub struct SbusEncode {
    /// Channel values clamped to 880..=2159 µs.
    pub clamped: u64,
}

fn build_encode(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(SbusEncode::default()))
}

impl SbusEncode {
    pub fn encode(&mut self, rc: &RcChannels) -> SerialFrame {
        let (f, clamped) = SbusFrame::from_rc(rc);
        self.clamped += u64::from(clamped);
        let bytes = f.pack();
        let mut out = SerialFrame {
            len: FRAME_LEN as u16,
            ..SerialFrame::default()
        };
        out.data.0[..FRAME_LEN].copy_from_slice(&bytes);
        out
    }
}

impl Block for SbusEncode {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        if let Some(rc) = io.read(RC_IN).copied() {
            let f = self.encode(&rc);
            io.write(FRAME_OUT, f);
            io.count_to(CLAMPED, self.clamped);
        }
    }
}

const FRAME_IN: In<SerialFrame> = In::new(0, "frame", "SBUS bytes, any chunking").required();
const RC_OUT: Out<RcChannels> = Out::new(0, "rc", "Decoded channels, µs");
const STATUS: Out<LinkStats> = Out::new(1, "status", "Decoder counters");
const DECODE_HEALTH: Out<Health> = Out::health(2, crate::link_health::COUNTERS);

pub const DECODE_SPEC: BlockSpec = BlockSpec {
    kind: "sbus_decode",
    doc: "SBUS streaming decoder: resynchronises on header 0x0F + footer 0x00 25 bytes apart, \
          us = 5 raw / 8 + 880 (Betaflight), failsafe flag -> rc.failsafe, frame-lost only \
          counted; holds the last good channels, failsafe after `signal_timeout`.",
    inputs: &[FRAME_IN.spec()],
    outputs: &[RC_OUT.spec(), STATUS.spec(), DECODE_HEALTH.spec()],
    params: &[ParamSpec::new(
        "signal_timeout",
        ParamKind::Float {
            min: 0.01,
            max: 10.0,
        },
        "s",
    )
    .default("0.3")
    .doc("no good frame for this long -> failsafe")],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 100,
    build: build_decode,
    portable: true,
};

/// The `sbus_decode` block.
#[derive(Clone, Debug)]
pub struct SbusDecode {
    pub decoder: SbusDecoder,
    holder: Holder,
}

fn build_decode(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(SbusDecode::new(ctx.timeout_ticks(
        "signal_timeout",
        p.f64("signal_timeout")?,
    )?)))
}

impl SbusDecode {
    pub fn new(timeout_ticks: Tick) -> Self {
        Self {
            decoder: SbusDecoder::new(),
            holder: Holder::new(timeout_ticks),
        }
    }

    /// One release: `frame` is the fresh input, if any. Returns what to publish.
    pub fn process(
        &mut self,
        frame: Option<&SerialFrame>,
        now: Tick,
    ) -> (Option<RcChannels>, LinkStats) {
        let mut out = None;
        if let Some(f) = frame.and_then(|f| self.decoder.push_bytes(f.bytes())) {
            out = Some(self.holder.good(f.to_rc(), now));
        }
        let mut lost = false;
        if out.is_none() {
            out = self.holder.hold(frame.is_some(), now, &mut lost);
        }
        self.decoder.stats.signal_lost = lost;
        (out, self.decoder.stats)
    }
}

impl Block for SbusDecode {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let frame = io.fresh(FRAME_IN).copied();
        let (rc, stats) = self.process(frame.as_ref(), ctx.tick);
        if let Some(rc) = rc {
            io.write(RC_OUT, rc);
        }
        io.write(STATUS, stats);
        crate::link_health::count(io, &stats);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The well-known all-centre frame (raw 992 on every channel).
    const CENTRE: [u8; 25] = [
        0x0F, 0xE0, 0x03, 0x1F, 0xF8, 0xC0, 0x07, 0x3E, 0xF0, 0x81, 0x0F, 0x7C, 0xE0, 0x03, 0x1F,
        0xF8, 0xC0, 0x07, 0x3E, 0xF0, 0x81, 0x0F, 0x7C, 0x00, 0x00,
    ];

    #[test]
    fn betaflight_scaling_end_points() {
        assert_eq!(raw_to_us(173), 988);
        assert_eq!(raw_to_us(992), 1500);
        assert_eq!(raw_to_us(1812), 2012);
        assert_eq!(us_to_raw(988), 173);
        assert_eq!(us_to_raw(1500), 992);
        assert_eq!(us_to_raw(2012), 1812);
        assert_eq!((us_to_raw(0), us_to_raw(u16::MAX)), (0, 2047));
    }

    #[test]
    fn us_round_trip_is_exact_and_raw_within_one() {
        for us in US_MIN..=US_MAX {
            let raw = us_to_raw(us);
            assert!(raw <= 2047);
            assert_eq!(raw_to_us(raw), us, "us {us}");
        }
        for raw in 0..=2047u16 {
            let back = us_to_raw(raw_to_us(raw));
            assert!(back.abs_diff(raw) <= 1, "raw {raw} -> {back}");
            assert_eq!(raw_to_us(back), raw_to_us(raw));
        }
    }

    #[test]
    fn known_frames() {
        let f = SbusFrame {
            raw: [992; 16],
            flags: 0,
        };
        assert_eq!(f.pack(), CENTRE);
        assert_eq!(SbusFrame::parse(&CENTRE), Some(f));
        // channel 0 = 0x7FF only: the first 11 bits
        let mut g = SbusFrame::default();
        g.raw[0] = 0x7FF;
        let b = g.pack();
        assert_eq!(&b[..4], &[0x0F, 0xFF, 0x07, 0x00]);
        // channel 15 = 0x7FF: the last 11 bits, bytes 21 (top 3 bits) and 22
        let mut h = SbusFrame::default();
        h.raw[15] = 0x7FF;
        let b = h.pack();
        assert_eq!(&b[20..25], &[0x00, 0xE0, 0xFF, 0x00, 0x00]);
        // channels 100, 200, ... 1600 with frame-lost + failsafe (from an independent
        // bit-by-bit packer)
        let raw: [u16; 16] = core::array::from_fn(|i| 100 * (i as u16 + 1));
        let k = SbusFrame { raw, flags: 0x0C };
        let expect = [
            0x0F, 0x64, 0x40, 0x06, 0x4B, 0x20, 0x43, 0x1F, 0x2C, 0xF1, 0x0A, 0x64, 0x84, 0x43,
            0x1F, 0x13, 0x61, 0x49, 0x51, 0xBC, 0x72, 0x17, 0xC8, 0x0C, 0x00,
        ];
        assert_eq!(k.pack(), expect);
        let p = SbusFrame::parse(&expect).unwrap();
        assert!(p.failsafe() && p.frame_lost());
        assert_eq!(p.raw, raw);
    }

    #[test]
    fn flags_failsafe_and_frame_lost() {
        let mut d = SbusDecode::new(1000);
        let mut b = CENTRE;
        b[23] = FLAG_FRAME_LOST;
        let (rc, s) = d.process(Some(&SerialFrame::from_bytes(&b).unwrap()), 0);
        let rc = rc.unwrap();
        assert!(!rc.failsafe, "frame lost is only counted");
        assert_eq!((rc.us[0], rc.count), (1500, 16));
        assert_eq!(s.frame_lost, 1);
        b[23] = FLAG_FAILSAFE;
        let (rc, s) = d.process(Some(&SerialFrame::from_bytes(&b).unwrap()), 1);
        assert!(rc.unwrap().failsafe);
        assert_eq!(s.failsafe_frames, 1);
        // encoder sets the flag
        let r = RcChannels {
            failsafe: true,
            ..RcChannels::default()
        };
        let f = SbusEncode::default().encode(&r);
        assert_eq!(f.bytes()[23], FLAG_FAILSAFE);
    }

    #[test]
    fn resync_after_false_header_and_counts() {
        let mut d = SbusDecoder::new();
        // garbage: 3 junk bytes, then a false header 10 bytes before the real frame
        let mut s = vec![0x55, 0xAA, 0x01, 0x0F, 1, 2, 3, 4, 5, 6, 7, 8, 9];
        s.extend_from_slice(&CENTRE);
        let got = d.push_bytes(&s).unwrap();
        assert_eq!(got.raw, [992; 16]);
        assert_eq!(d.stats.frames, 1);
        assert_eq!(d.stats.bad_frames, 1);
        // 3 junk + the false header + 9 bytes to the real header
        assert_eq!(d.stats.bytes_skipped, 13);
        // chunked one byte at a time gives the same
        let mut e = SbusDecoder::new();
        let mut n = 0;
        for b in &s {
            n += usize::from(e.push_bytes(&[*b]).is_some());
        }
        assert_eq!((n, e.stats), (1, d.stats));
    }

    #[test]
    fn block_holds_and_times_out() {
        let mut d = SbusDecode::new(30);
        assert_eq!(
            d.process(Some(&SerialFrame::from_bytes(&[1, 2, 3]).unwrap()), 0)
                .0,
            None
        );
        let good = SerialFrame::from_bytes(&CENTRE).unwrap();
        assert!(d.process(Some(&good), 10).0.is_some());
        let junk = SerialFrame::from_bytes(&[0x42; 25]).unwrap();
        assert_eq!(d.process(Some(&junk), 20).0.map(|r| r.us[0]), Some(1500));
        assert_eq!(d.process(None, 40).0, None);
        let (rc, s) = d.process(None, 41);
        assert!(rc.unwrap().failsafe && s.signal_lost);
    }

    fn frame_strategy() -> impl Strategy<Value = SbusFrame> {
        (proptest::array::uniform16(0u16..2048), 0u8..16)
            .prop_map(|(raw, flags)| SbusFrame { raw, flags })
    }

    proptest! {
        #[test]
        fn garbage_never_panics_or_yields_out_of_range(
            chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..64), 0..30),
        ) {
            let mut d = SbusDecode::new(100);
            for (i, c) in chunks.iter().enumerate() {
                let f = SerialFrame::from_bytes(c).unwrap();
                if let (Some(rc), _) = d.process(Some(&f), i as u64) {
                    for v in &rc.us {
                        prop_assert!((US_MIN..=US_MAX).contains(v));
                    }
                }
            }
        }

        #[test]
        fn round_trip(f in frame_strategy()) {
            let b = f.pack();
            prop_assert_eq!(SbusFrame::parse(&b), Some(f));
            let mut d = SbusDecoder::new();
            prop_assert_eq!(d.push_bytes(&b), Some(f));
        }

        #[test]
        fn us_round_trip_through_blocks(us in proptest::array::uniform16(US_MIN..=US_MAX), fs in any::<bool>()) {
            let rc = RcChannels { us, count: 16, failsafe: fs };
            let frame = SbusEncode::default().encode(&rc);
            let (got, _) = SbusDecode::new(10).process(Some(&frame), 0);
            prop_assert_eq!(got, Some(rc));
        }

        #[test]
        fn frame_found_in_garbage(
            pre in proptest::collection::vec(any::<u8>(), 0..80),
            post in proptest::collection::vec(any::<u8>(), 0..30),
            f in frame_strategy(),
            split in 0usize..200,
        ) {
            let frame = f.pack();
            // a false frame overlapping the real one cannot be told apart without
            // timing; exclude exactly that case (rare)
            let mut s = pre.clone();
            s.extend_from_slice(&frame);
            let start = pre.len();
            let false_sync = (start.saturating_sub(24)..start).any(|p| {
                s[p] == HEADER && s[p + 24] == FOOTER && s[p + 23] & 0xF0 == 0
            });
            prop_assume!(!false_sync);
            s.extend_from_slice(&post);
            let mut d = SbusDecoder::new();
            let cut = split.min(s.len());
            let mut found = false;
            for part in [&s[..cut], &s[cut..]] {
                for b in part {
                    if d.push(*b) == Some(f) {
                        found = true;
                    }
                }
            }
            prop_assert!(found);
        }
    }
}
