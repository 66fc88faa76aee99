//! PPM (pulse position modulation, 3.2.4 and Fig. 3.2) encoding and decoding, blocks
//! `ppm_encode` and `ppm_decode`.
//!
//! Fig. 3.2: "The information part relating to a single channel is contained within
//! the time interval between two consecutive peaks. Once the status of each channel
//! has been sent, a time value greater than the maximum value that the single channel
//! can assume is expected. This is done to separate one frame of pulses from the next."
//!
//! **Representation.** A PPM frame is the sequence of intervals between consecutive
//! pulse edges, in µs: `channels` channel intervals (default 8) followed by one sync
//! gap. The encoder makes the frame last `frame_us` (default 22 500 µs, i.e. 44.4 Hz):
//! `sync = max(frame_us − Σ channels, 3500)`. In a [`SerialFrame`] each interval is a
//! little-endian `u16`: bytes `2i, 2i+1` hold interval `i`; 8 channels + sync = 18
//! bytes, 16 channels + sync = 34 bytes. (This is how a capture driver hands edge
//! timings to the decoder, and how a PPM generator driver receives them.)
//!
//! **Decoding** ([`PpmDecoder`], a stream of intervals split anywhere between
//! `SerialFrame`s): an interval longer than 3000 µs is a sync gap; the intervals
//! between two sync gaps form a frame, accepted only if there are exactly `channels`
//! of them and each lies in 700..=2300 µs. Intervals before the first sync gap are
//! skipped (counted in `bytes_skipped`, unit: intervals); a rejected frame is counted
//! (`bad_frames`, `length_errors` for a wrong count) and the decoder waits for the next
//! sync gap (`resyncs`). An odd byte count in one `SerialFrame` drops the last byte,
//! counts a length error and spoils the frame in progress. Nothing panics on any input.
//!
//! Blocks:
//! * `ppm_encode` (44 Hz): input `rc` ([`RcChannels`], latest sample resent every
//!   release as a PPM generator does), output `frame` ([`SerialFrame`]). Channels are
//!   clamped to 700..=2300 µs (counted). Safe behaviour: while `rc.failsafe` is set and
//!   `stop_on_failsafe` is true, no frame is sent, which is how a PPM flight
//!   controller detects signal loss and runs its own failsafe.
//! * `ppm_decode` (44 Hz): input `frame` ([`SerialFrame`]), outputs `rc`
//!   ([`RcChannels`], `count = channels`) and `status` ([`LinkStats`]). Publishes the
//!   channels of each good frame; on a frame with only bad data it republishes the last
//!   good channels; when no good frame arrived for `signal_timeout` s it publishes the
//!   last good channels with `failsafe = true` (nothing before the first good frame).

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{Health, LinkStats, RcChannels, SerialFrame};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

/// Default channel count.
pub const PPM_CHANNELS: usize = 8;
/// Most channels a frame may carry (RcChannels holds 16).
pub const MAX_CHANNELS: usize = 16;
/// Default frame length, µs (44.4 Hz).
pub const FRAME_US: u32 = 22_500;
/// An interval longer than this is a sync gap, µs.
pub const SYNC_THRESHOLD_US: u16 = 3000;
/// Shortest sync gap the encoder emits, µs.
pub const MIN_SYNC_US: u16 = 3500;
/// Valid channel interval range, µs.
pub const MIN_VALID_US: u16 = 700;
/// Valid channel interval range, µs.
pub const MAX_VALID_US: u16 = 2300;

/// Intervals of one frame (channels + sync gap).
pub type Intervals = [u16; MAX_CHANNELS + 1];

/// Encodes `channels` into intervals; returns the number of intervals (`len + 1`).
/// Values are clamped to 700..=2300 µs; `clamped` counts them.
pub fn encode_intervals(
    channels: &[u16],
    frame_us: u32,
    out: &mut Intervals,
    clamped: &mut u64,
) -> usize {
    let n = channels.len().min(MAX_CHANNELS);
    let mut sum = 0u32;
    for (o, &v) in out.iter_mut().zip(&channels[..n]) {
        let c = v.clamp(MIN_VALID_US, MAX_VALID_US);
        if c != v {
            *clamped += 1;
        }
        *o = c;
        sum += u32::from(c);
    }
    let sync = frame_us
        .saturating_sub(sum)
        .clamp(u32::from(MIN_SYNC_US), u32::from(u16::MAX));
    out[n] = sync as u16;
    n + 1
}

/// Packs intervals into a frame, little-endian u16 each.
pub fn pack(intervals: &[u16]) -> SerialFrame {
    let mut f = SerialFrame::default();
    let n = intervals.len().min(32);
    for (i, v) in intervals[..n].iter().enumerate() {
        let b = v.to_le_bytes();
        f.data.0[2 * i] = b[0];
        f.data.0[2 * i + 1] = b[1];
    }
    f.len = (2 * n) as u16;
    f
}

/// Encodes an `RcChannels` (its first `channels` values) into a PPM `SerialFrame`.
pub fn encode_frame(
    rc: &RcChannels,
    channels: usize,
    frame_us: u32,
    clamped: &mut u64,
) -> SerialFrame {
    let mut iv = [0u16; MAX_CHANNELS + 1];
    let n = encode_intervals(
        &rc.us[..channels.min(MAX_CHANNELS)],
        frame_us,
        &mut iv,
        clamped,
    );
    pack(&iv[..n])
}

/// Streaming PPM decoder over intervals.
#[derive(Clone, Debug)]
pub struct PpmDecoder {
    channels: usize,
    buf: [u16; MAX_CHANNELS],
    /// Intervals seen since the last sync gap.
    n: usize,
    synced: bool,
    bad: bool,
    pub stats: LinkStats,
}

impl PpmDecoder {
    /// `channels` is clamped to 1..=16.
    pub fn new(channels: usize) -> Self {
        Self {
            channels: channels.clamp(1, MAX_CHANNELS),
            buf: [0; MAX_CHANNELS],
            n: 0,
            synced: false,
            bad: false,
            stats: LinkStats::default(),
        }
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    fn reject(&mut self) {
        self.stats.bad_frames += 1;
        self.stats.resyncs += 1;
    }

    /// Feeds one interval (µs); returns the channels when it completes a good frame.
    pub fn push_interval(&mut self, us: u16) -> Option<[u16; MAX_CHANNELS]> {
        if us > SYNC_THRESHOLD_US {
            let mut out = None;
            if self.synced {
                if self.n != self.channels {
                    self.stats.length_errors += 1;
                    self.reject();
                } else if self.bad {
                    self.reject();
                } else {
                    self.stats.frames += 1;
                    out = Some(self.buf);
                }
            }
            self.synced = true;
            self.n = 0;
            self.bad = false;
            return out;
        }
        if !self.synced {
            self.stats.bytes_skipped += 1;
            return None;
        }
        if !(MIN_VALID_US..=MAX_VALID_US).contains(&us) {
            self.bad = true;
        }
        if let Some(slot) = self.buf.get_mut(self.n).filter(|_| self.n < self.channels) {
            *slot = us;
        }
        self.n = self.n.saturating_add(1);
        None
    }

    /// Feeds little-endian u16 intervals; returns the last good frame completed.
    pub fn push_bytes(&mut self, bytes: &[u8]) -> Option<[u16; MAX_CHANNELS]> {
        let mut last = None;
        let chunks = bytes.chunks_exact(2);
        let odd = !chunks.remainder().is_empty();
        for c in chunks {
            if let Some(f) = self.push_interval(u16::from_le_bytes([c[0], c[1]])) {
                last = Some(f);
            }
        }
        if odd {
            self.stats.length_errors += 1;
            self.bad = true;
        }
        last
    }
}

const RC_IN: In<RcChannels> = In::new(0, "rc", "Channels to send, µs").required();
const FRAME_OUT: Out<SerialFrame> = Out::new(0, "frame", "PPM intervals, u16 LE, µs");
const CLAMPED: Counter = Counter::new(0, "clamped", "channel values clamped to 700..=2300 µs");
const SUPPRESSED: Counter = Counter::new(
    1,
    "suppressed",
    "releases with no frame sent because of failsafe",
);
const ENCODE_HEALTH: Out<Health> = Out::health(1, &[CLAMPED.spec(), SUPPRESSED.spec()]);

pub const ENCODE_SPEC: BlockSpec = BlockSpec {
    kind: "ppm_encode",
    doc: "PPM encoder (Fig. 3.2): RC channels -> intervals (channels + sync gap, 22.5 ms frame) \
          as little-endian u16 in a SerialFrame; sends nothing while rc.failsafe.",
    inputs: &[RC_IN.spec()],
    outputs: &[FRAME_OUT.spec(), ENCODE_HEALTH.spec()],
    params: &[
        ParamSpec::new("channels", ParamKind::Int { min: 1, max: 16 }, "1")
            .default("8")
            .doc("channels per frame"),
        ParamSpec::new(
            "frame_us",
            ParamKind::Int {
                min: 5000,
                max: 60000,
            },
            "us",
        )
        .default("22500")
        .doc("frame length (sync gap fills the rest, at least 3500 µs)"),
        ParamSpec::new("stop_on_failsafe", ParamKind::Bool, "1")
            .default("true")
            .doc("send no frame while the input reports failsafe (signal loss for the FC)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build: build_encode,
    portable: true,
};

/// The `ppm_encode` block.
#[derive(Clone, Debug)]
pub struct PpmEncode {
    channels: usize,
    frame_us: u32,
    stop_on_failsafe: bool,
    /// Channel values clamped to 700..=2300 µs.
    pub clamped: u64,
    /// Releases with no frame sent because of failsafe.
    pub suppressed: u64,
}

fn build_encode(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(PpmEncode {
        channels: usize::try_from(p.i64("channels")?).unwrap_or(PPM_CHANNELS),
        frame_us: u32::try_from(p.i64("frame_us")?).unwrap_or(FRAME_US),
        stop_on_failsafe: p.bool("stop_on_failsafe")?,
        clamped: 0,
        suppressed: 0,
    }))
}

impl PpmEncode {
    /// The frame to send for `rc`, or `None` when suppressed by failsafe.
    pub fn encode(&mut self, rc: &RcChannels) -> Option<SerialFrame> {
        if rc.failsafe && self.stop_on_failsafe {
            self.suppressed += 1;
            return None;
        }
        Some(encode_frame(
            rc,
            self.channels,
            self.frame_us,
            &mut self.clamped,
        ))
    }
}

impl Block for PpmEncode {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let Some(rc) = io.read(RC_IN).copied() else {
            return;
        };
        if let Some(f) = self.encode(&rc) {
            io.write(FRAME_OUT, f);
        }
        io.count_to(CLAMPED, self.clamped);
        io.count_to(SUPPRESSED, self.suppressed);
    }
}

const FRAME_IN: In<SerialFrame> = In::new(0, "frame", "PPM intervals, u16 LE, µs").required();
const RC_OUT: Out<RcChannels> = Out::new(0, "rc", "Decoded channels, µs");
const STATUS: Out<LinkStats> = Out::new(1, "status", "Decoder counters");
const DECODE_HEALTH: Out<Health> = Out::health(2, crate::link_health::COUNTERS);

pub const DECODE_SPEC: BlockSpec = BlockSpec {
    kind: "ppm_decode",
    doc: "PPM decoder: resynchronises on the sync gap (> 3000 µs), rejects frames with a wrong \
          channel count or intervals outside 700..2300 µs, holds the last good channels, \
          failsafe after `signal_timeout` without a good frame.",
    inputs: &[FRAME_IN.spec()],
    outputs: &[RC_OUT.spec(), STATUS.spec(), DECODE_HEALTH.spec()],
    params: &[
        ParamSpec::new("channels", ParamKind::Int { min: 1, max: 16 }, "1")
            .default("8")
            .doc("channels per frame expected"),
        ParamSpec::new(
            "signal_timeout",
            ParamKind::Float {
                min: 0.01,
                max: 10.0,
            },
            "s",
        )
        .default("0.3")
        .doc("no good frame for this long -> failsafe"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build: build_decode,
    portable: true,
};

/// Holds the last good channels of a decoder and its signal-loss timer (shared by
/// `ppm_decode` and `sbus_decode`).
#[derive(Clone, Debug)]
pub struct Holder {
    pub last: Option<RcChannels>,
    last_tick: Tick,
    timeout_ticks: Tick,
}

impl Holder {
    pub fn new(timeout_ticks: Tick) -> Self {
        Self {
            last: None,
            last_tick: 0,
            timeout_ticks,
        }
    }

    /// A good frame at `now`.
    pub fn good(&mut self, rc: RcChannels, now: Tick) -> RcChannels {
        self.last = Some(rc);
        self.last_tick = now;
        rc
    }

    /// What to publish at `now` when `fresh` input (possibly bad) arrived or not:
    /// the held channels, flagged failsafe after the timeout. Sets `signal_lost`.
    pub fn hold(&self, fresh: bool, now: Tick, signal_lost: &mut bool) -> Option<RcChannels> {
        let mut rc = self.last?;
        let lost = now.saturating_sub(self.last_tick) > self.timeout_ticks;
        *signal_lost = lost;
        if lost {
            rc.failsafe = true;
            Some(rc)
        } else if fresh {
            Some(rc)
        } else {
            None
        }
    }
}

/// The `ppm_decode` block.
#[derive(Clone, Debug)]
pub struct PpmDecode {
    pub decoder: PpmDecoder,
    holder: Holder,
}

fn build_decode(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(PpmDecode::new(
        usize::try_from(p.i64("channels")?).unwrap_or(PPM_CHANNELS),
        ctx.timeout_ticks("signal_timeout", p.f64("signal_timeout")?)?,
    )))
}

impl PpmDecode {
    pub fn new(channels: usize, timeout_ticks: Tick) -> Self {
        Self {
            decoder: PpmDecoder::new(channels),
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
        if let Some(f) = frame
            && let Some(ch) = self.decoder.push_bytes(f.bytes())
        {
            let mut rc = RcChannels {
                count: self.decoder.channels() as u8,
                ..RcChannels::default()
            };
            let n = self.decoder.channels();
            rc.us[..n].copy_from_slice(&ch[..n]);
            out = Some(self.holder.good(rc, now));
        }
        let mut lost = false;
        if out.is_none() {
            out = self.holder.hold(frame.is_some(), now, &mut lost);
        }
        self.decoder.stats.signal_lost = lost;
        (out, self.decoder.stats)
    }
}

impl Block for PpmDecode {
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

    fn rc8(v: [u16; 8]) -> RcChannels {
        let mut r = RcChannels::default();
        r.us[..8].copy_from_slice(&v);
        r
    }

    #[test]
    fn frame_layout_by_hand() {
        let mut c = 0;
        let f = encode_frame(
            &rc8([1000, 1100, 1200, 1300, 1400, 1500, 1600, 2000]),
            8,
            FRAME_US,
            &mut c,
        );
        assert_eq!(f.len, 18);
        // sum = 11100 -> sync = 22500 - 11100 = 11400 = 0x2C88
        assert_eq!(&f.bytes()[..4], &[0xE8, 0x03, 0x4C, 0x04]); // 1000, 1100
        assert_eq!(&f.bytes()[16..18], &[0x88, 0x2C]);
        // 16 channels at 2000 -> 32000 > 22500: minimum sync gap
        let r = RcChannels {
            us: [2000; 16],
            ..RcChannels::default()
        };
        let f = encode_frame(&r, 16, FRAME_US, &mut c);
        assert_eq!(f.len, 34);
        assert_eq!(
            u16::from_le_bytes([f.bytes()[32], f.bytes()[33]]),
            MIN_SYNC_US
        );
        assert_eq!(c, 0);
    }

    #[test]
    fn decoder_needs_a_sync_first_then_decodes() {
        let mut d = PpmDecoder::new(8);
        let mut c = 0;
        let f = encode_frame(
            &rc8([1000, 1100, 1200, 1300, 1400, 1500, 1600, 2000]),
            8,
            FRAME_US,
            &mut c,
        );
        // the first frame ends with the first sync: its channels come before any sync
        assert_eq!(d.push_bytes(f.bytes()), None);
        assert_eq!(d.stats.bytes_skipped, 8);
        let got = d.push_bytes(f.bytes()).unwrap();
        assert_eq!(&got[..8], &[1000, 1100, 1200, 1300, 1400, 1500, 1600, 2000]);
        assert_eq!(d.stats.frames, 1);
        assert_eq!(d.stats.bad_frames, 0);
    }

    #[test]
    fn rejects_bad_frames_and_recovers() {
        let mut d = PpmDecoder::new(8);
        d.push_interval(9000);
        // out of range
        for v in [1500, 1500, 650, 1500, 1500, 1500, 1500, 1500, 9000] {
            assert_eq!(d.push_interval(v), None);
        }
        assert_eq!((d.stats.bad_frames, d.stats.length_errors), (1, 0));
        // 7 channels
        for v in [1500; 7] {
            d.push_interval(v);
        }
        assert_eq!(d.push_interval(5000), None);
        assert_eq!((d.stats.bad_frames, d.stats.length_errors), (2, 1));
        // 9 channels
        for v in [1500; 9] {
            d.push_interval(v);
        }
        assert_eq!(d.push_interval(5000), None);
        assert_eq!(d.stats.length_errors, 2);
        // 2500 µs: neither a channel nor a sync gap
        for v in [1500, 1500, 1500, 2500, 1500, 1500, 1500, 1500] {
            d.push_interval(v);
        }
        assert_eq!(d.push_interval(5000), None);
        assert_eq!(d.stats.bad_frames, 4);
        for v in [1500; 8] {
            d.push_interval(v);
        }
        assert!(d.push_interval(5000).is_some());
        assert_eq!(d.stats.frames, 1);
        // odd byte count spoils the frame in progress
        let mut c = 0;
        let f = encode_frame(&rc8([1500; 8]), 8, FRAME_US, &mut c);
        assert_eq!(d.push_bytes(&f.bytes()[..17]), None);
        assert_eq!(d.stats.length_errors, 3);
        assert_eq!(
            d.push_bytes(f.bytes()),
            None,
            "frame after the odd chunk is spoilt"
        );
        assert!(d.push_bytes(f.bytes()).is_some());
    }

    #[test]
    fn block_holds_then_fails_safe() {
        let mut b = PpmDecode::new(8, 100);
        let mut c = 0;
        let good = encode_frame(&rc8([1200; 8]), 8, FRAME_US, &mut c);
        assert_eq!(
            b.process(Some(&good), 0).0,
            None,
            "nothing before the first good frame"
        );
        let (rc, s) = b.process(Some(&good), 10);
        let rc = rc.unwrap();
        assert_eq!((rc.us[0], rc.count, rc.failsafe), (1200, 8, false));
        assert_eq!(s.frames, 1);
        // garbage: last good republished
        let bad = pack(&[1500, 100, 1500, 1500, 1500, 1500, 1500, 1500, 9000]);
        let (rc, s) = b.process(Some(&bad), 20);
        assert_eq!(rc.unwrap().us[0], 1200);
        assert_eq!(s.bad_frames, 1);
        // no input: nothing new until the timeout
        assert_eq!(b.process(None, 110).0, None);
        let (rc, s) = b.process(None, 111);
        assert!(rc.unwrap().failsafe && s.signal_lost);
        let (rc, s) = b.process(Some(&good), 120);
        assert!(!rc.unwrap().failsafe && !s.signal_lost);
    }

    #[test]
    fn encoder_suppresses_on_failsafe() {
        let mut e = PpmEncode {
            channels: 8,
            frame_us: FRAME_US,
            stop_on_failsafe: true,
            clamped: 0,
            suppressed: 0,
        };
        let mut r = rc8([3000, 100, 1500, 1500, 1500, 1500, 1500, 1500]);
        let f = e.encode(&r).unwrap();
        assert_eq!(&f.bytes()[..4], &[0xFC, 0x08, 0xBC, 0x02]); // 2300, 700
        assert_eq!(e.clamped, 2);
        r.failsafe = true;
        assert!(e.encode(&r).is_none());
        assert_eq!(e.suppressed, 1);
    }

    proptest! {
        #[test]
        fn garbage_never_panics_or_yields_out_of_range(
            chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..64), 0..20),
            channels in 1usize..=16,
        ) {
            let mut d = PpmDecoder::new(channels);
            for c in &chunks {
                if let Some(f) = d.push_bytes(c) {
                    for v in &f[..channels] {
                        prop_assert!((MIN_VALID_US..=MAX_VALID_US).contains(v));
                    }
                }
            }
        }

        #[test]
        fn round_trip(ch in proptest::collection::vec(700u16..=2300, 1..=16), frame_us in 5000u32..60000) {
            let mut r = RcChannels::default();
            r.us[..ch.len()].copy_from_slice(&ch);
            let mut c = 0;
            let f = encode_frame(&r, ch.len(), frame_us, &mut c);
            prop_assert_eq!(c, 0);
            let mut d = PpmDecoder::new(ch.len());
            d.push_interval(9000);
            let got = d.push_bytes(f.bytes()).unwrap();
            prop_assert_eq!(&got[..ch.len()], &ch[..]);
        }

        #[test]
        fn frame_found_after_garbage(
            garbage in proptest::collection::vec(any::<u16>(), 0..40),
            ch in proptest::array::uniform8(700u16..=2300),
        ) {
            let mut d = PpmDecoder::new(8);
            for g in &garbage {
                d.push_interval(*g);
            }
            let mut c = 0;
            let f = encode_frame(&rc8(ch), 8, FRAME_US, &mut c);
            // after garbage the first frame may be eaten as resynchronisation (its
            // channels complete whatever frame the garbage started); the second is found
            let _ = d.push_bytes(f.bytes());
            let got = d.push_bytes(f.bytes());
            prop_assert_eq!(got.map(|g| g[..8].to_vec()), Some(ch.to_vec()));
        }
    }
}
