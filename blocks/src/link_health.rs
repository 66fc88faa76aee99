//! The health counters of the link decoders (`ppm_decode`, `sbus_decode`,
//! `link_decode`): the error counts of their [`LinkStats`], mirrored on the standard
//! `health` output so that every block reports rejected input the same way. A count a
//! codec does not have stays zero.

use dart_framework::Io;
use dart_framework::block::{Counter, CounterSpec};
use dart_framework::msg::LinkStats;

const BAD_FRAMES: Counter = Counter::new(0, "bad_frames", "frames rejected (all causes)");
const BYTES_SKIPPED: Counter = Counter::new(
    1,
    "bytes_skipped",
    "bytes (PPM: intervals) discarded while searching for a frame start",
);
const RESYNCS: Counter = Counter::new(2, "resyncs", "times synchronisation was searched again");
const CRC_ERRORS: Counter = Counter::new(3, "crc_errors", "mixer link: CRC mismatches");
const LENGTH_ERRORS: Counter = Counter::new(
    4,
    "length_errors",
    "mixer link: bad length field; PPM: wrong channel count or odd byte count",
);
const TYPE_ERRORS: Counter = Counter::new(
    5,
    "type_errors",
    "mixer link: unknown message type or malformed payload",
);
const FRAME_LOST: Counter = Counter::new(
    6,
    "frame_lost",
    "SBUS: frames flagged frame-lost; mixer link: sequence gaps",
);
const FAILSAFE_FRAMES: Counter =
    Counter::new(7, "failsafe_frames", "SBUS: frames flagged failsafe");

/// The counters, for `Out::health(index, COUNTERS)`.
pub(crate) const COUNTERS: &[CounterSpec] = &[
    BAD_FRAMES.spec(),
    BYTES_SKIPPED.spec(),
    RESYNCS.spec(),
    CRC_ERRORS.spec(),
    LENGTH_ERRORS.spec(),
    TYPE_ERRORS.spec(),
    FRAME_LOST.spec(),
    FAILSAFE_FRAMES.spec(),
];

/// Raises the health counters to the decoder's running totals.
pub(crate) fn count(io: &mut Io<'_>, s: &LinkStats) {
    io.count_to(BAD_FRAMES, s.bad_frames);
    io.count_to(BYTES_SKIPPED, s.bytes_skipped);
    io.count_to(RESYNCS, s.resyncs);
    io.count_to(CRC_ERRORS, s.crc_errors);
    io.count_to(LENGTH_ERRORS, s.length_errors);
    io.count_to(TYPE_ERRORS, s.type_errors);
    io.count_to(FRAME_LOST, s.frame_lost);
    io.count_to(FAILSAFE_FRAMES, s.failsafe_frames);
}
