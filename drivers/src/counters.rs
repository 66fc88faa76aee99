//! Per-driver health counters: what a driver saw, kept as plain numbers so that a later
//! health output can publish them (and `dart devices` can print them) without knowing the
//! device. Every driver owns one [`DriverCounters`] and hands out copies.

/// What one driver delivered, dropped and rejected since it was opened.
///
/// A sample is "ok" when it passed every check and was handed on (for the camera: put in
/// the newest-frame slot). `dropped` counts good samples that were overwritten before the
/// consumer took them (the consumer was busy): they are not queued. The other counters
/// count samples that were rejected and never handed on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriverCounters {
    /// Good samples handed on.
    pub ok: u64,
    /// Good samples overwritten by a newer one before the consumer took them.
    pub dropped: u64,
    /// Samples of the wrong size (a camera frame that is not the configured width x height).
    pub bad_size: u64,
    /// Samples of the wrong format (a camera frame that is neither 8-bit grey nor 8-bit BGR).
    pub bad_format: u64,
    /// Good samples that needed a conversion first (a camera frame re-read as BGR and
    /// converted to grey); also counted in `ok`.
    pub converted: u64,
    /// Failed reads: an I2C transfer that was not acknowledged or failed on the bus, a
    /// camera frame that was grabbed but could not be retrieved.
    pub bus_errors: u64,
    /// Samples whose device timestamp was missing or implausible and which were stamped
    /// when the driver read them instead (see the camera module).
    pub stamp_fallbacks: u64,
    /// CLOCK_MONOTONIC time of the newest good sample, ns.
    pub last_capture_ns: Option<u64>,
}
