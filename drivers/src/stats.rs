//! The counters every driver keeps, one struct for all of them (serial, MAVLink, camera,
//! I2C): what it delivered, dropped and rejected since it was opened. Plain
//! `#[repr(C)]`, `Copy`, heap-free. Counters only grow; `last_arrival_ns` and `link_up`
//! describe the present. The driver nodes (`crate::node`) publish the ones that count
//! trouble on their standard `health` output, so they are recorded and replayed;
//! `dart devices` prints them.

/// Counters shared by every driver. A field a driver has no use for stays zero.
///
/// A sample is "ok" (`frames_ok`) when it passed every check and was handed on (for the
/// camera: put in the newest-frame slot). `dropped` counts good samples overwritten
/// before the consumer took them (the consumer was busy): they are not queued. The
/// other counters count samples that were rejected and never handed on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct DriverStats {
    /// Units delivered: byte chunks (serial), decoded messages (MAVLink), frames
    /// (camera), samples (I2C sensors).
    pub frames_ok: u64,
    /// Good samples overwritten by a newer one before the consumer took them.
    pub dropped: u64,
    /// Samples of the wrong size (a camera frame that is not the configured width x
    /// height).
    pub bad_size: u64,
    /// Samples of the wrong format (a camera frame that is neither 8-bit grey nor 8-bit
    /// BGR).
    pub bad_format: u64,
    /// Good samples that needed a conversion first (a camera frame re-read as BGR and
    /// converted to grey); also counted in `frames_ok`.
    pub converted: u64,
    /// Failed reads: an I2C transfer that was not acknowledged or failed on the bus, a
    /// camera frame that was grabbed but could not be retrieved.
    pub bus_errors: u64,
    /// Samples whose device timestamp was missing or implausible and which were stamped
    /// when the driver read them instead (see the camera module).
    pub stamp_fallbacks: u64,
    /// Bytes received.
    pub bytes: u64,
    /// Frames whose checksum did not match.
    pub bad_crc: u64,
    /// Frames with a bad structure: truncated, bad length, unknown message, payload
    /// that does not parse; on a UART also the kernel's framing/parity counters.
    pub framing_errors: u64,
    /// Bytes discarded while searching for a frame start.
    pub bytes_skipped: u64,
    /// Waits that ended without any data (one per read timeout).
    pub timeouts: u64,
    /// Link-lost events: hang-up/EIO, or silence longer than the driver's timeout.
    /// One per episode, not one per timeout.
    pub link_lost: u64,
    /// Successful reopens after a link loss.
    pub reopens: u64,
    /// Reopen attempts that failed.
    pub reopen_failures: u64,
    /// CLOCK_MONOTONIC ns of the last received byte, frame or sample (for the camera:
    /// its capture time; 0: never).
    pub last_arrival_ns: u64,
    /// Longest silence seen so far (ns between two arrivals, or since open).
    pub longest_silence_ns: u64,
    /// The link is up: open, and not silent for longer than the timeout.
    pub link_up: bool,
}

impl DriverStats {
    /// Records an arrival at `now_ns`, keeping the longest gap.
    pub fn arrival(&mut self, now_ns: u64, since_ns: u64) {
        self.longest_silence_ns = self.longest_silence_ns.max(now_ns.saturating_sub(since_ns));
        self.last_arrival_ns = now_ns;
    }
}
