//! Health counters every driver keeps (a later task publishes them as a health output
//! of the driver's source). Plain `#[repr(C)]`, `Copy`, heap-free, like a message, so
//! that turning them into one is a derive away. Counters only grow; `last_arrival_ns`
//! and `link_up` describe the present.

/// Counters shared by every driver. A field a driver has no use for stays zero.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct DriverStats {
    /// Units delivered: byte chunks (serial), decoded messages (MAVLink).
    pub frames_ok: u64,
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
    /// CLOCK_MONOTONIC ns of the last received byte or frame (0: never).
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
