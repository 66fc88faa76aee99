//! Serial ports (UART, USB CDC-ACM, USB-serial adapters): the byte pipe under the
//! mixer link (3.2.4, `blocks/src/mixer_link.rs`), SBUS (`blocks/src/sbus.rs`) and
//! MAVLink over a UART. This layer moves bytes; the blocks decode them.
//!
//! **Open** ([`SerialLink::open`]) is exclusive (TIOCEXCL and an exclusive `flock`, by
//! `serialport`), configures baud rate (any integer, through termios2 `BOTHER`: SBUS's
//! 100 000 and CRSF's 420 000 work), data bits, parity and stop bits, reads every
//! setting back and, with [`SerialConfig::require_exact`], refuses a device that did not
//! keep one. Input received before the open is discarded. With parity on, bytes that
//! fail the parity check are *dropped* (`IGNPAR`), not replaced by `0x00` (the Linux
//! default): SBUS has no checksum, and a zeroed channel byte would pass its decoder,
//! while a missing byte shifts the frame and fails the footer check.
//!
//! **Read** ([`SerialReader::read`]) waits at most [`SerialConfig::read_timeout`] and
//! returns what one `read(2)` gave, at most 64 bytes (one [`SerialFrame`]), stamped
//! with `CLOCK_MONOTONIC` right after the read: several chunks per release of the
//! consuming block at high byte rates (a rate-r source carries at most 64·r B/s). A
//! chunk may end anywhere inside a protocol frame; the decoders reassemble.
//!
//! **Link health**: no byte for [`SerialConfig::silence_timeout`] is reported once as
//! [`ReadEvent::LinkLost`] (`Silence`); the first byte after it restores the link. A
//! hang-up is link lost too: when a USB adapter is unplugged or a pseudo-terminal's
//! master side closes, the kernel hangs the tty up: `poll` reports `POLLHUP`, `read`
//! returns 0 (end of file) and `write` fails with `EIO`; `EIO`/`ENXIO`/`ENODEV` from
//! `read` are treated the same. Bytes still unread at the hang-up are discarded by the
//! kernel. After a hang-up the reader closes the device and, under
//! [`ReopenPolicy::Every`], tries to open the same path again (a udev
//! `/dev/serial/by-id/...` symlink finds a replugged adapter again). The sources this
//! layer feeds must publish nothing while no bytes arrive, so that the blocks'
//! timeouts see a stale input and take the safe path (3.2.6: the mixer hands control
//! back to the pilot).
//!
//! **Write** ([`SerialWriter::write`]) writes all bytes or fails within
//! [`SerialConfig::write_timeout`]; short writes are continued and counted.
//!
//! Pitfalls: a pseudo-terminal keeps a non-standard baud rate and two stop bits but
//! drops parity (and has no pacing: bytes arrive as fast as they are written), so
//! tests on a pty must set `require_exact = false`; the SBUS inversion is hardware
//! (a transistor on a Raspberry Pi, built into Teensy/STM32F7 UARTs); USB CDC-ACM
//! ignores the baud rate. Never read at SCHED_FIFO in a loop with a zero timeout.

use crate::clock::monotonic_ns;
use crate::error::{DriverError, ErrorKind, Result};
use crate::stats::DriverStats;
use dart_framework::msg::SerialFrame;
use serialport::{SerialPort, TTYPort};
use std::os::fd::AsRawFd;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

pub use serialport::{DataBits, Parity, StopBits};

/// Largest chunk one read returns (the capacity of a [`SerialFrame`]).
pub const CHUNK: usize = 64;

/// What to do after a hang-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReopenPolicy {
    /// Stay down ([`ReadEvent::Down`] from then on).
    Never,
    /// Try to open the same path again at this interval.
    Every(Duration),
}

/// Parameters of a serial link.
#[derive(Clone, Debug, PartialEq)]
pub struct SerialConfig {
    /// Device path: `/dev/ttyAMA0` (Pi UART), `/dev/ttyTHS1` (Jetson), `/dev/ttyACM0`
    /// (Teensy USB), or a stable `/dev/serial/by-id/...` link.
    pub path: String,
    /// Bits per second; any positive integer (100 000 for SBUS).
    pub baud: u32,
    pub data_bits: DataBits,
    pub parity: Parity,
    pub stop_bits: StopBits,
    /// Longest wait of one read before it returns [`ReadEvent::Idle`] (the poll slice;
    /// also the latency of noticing a silence). 1 ms ..= 1 s.
    pub read_timeout: Duration,
    /// No byte for this long is a link loss. Choose at least three frame periods of the
    /// far end (the mixer's telemetry at 44 Hz: ≥ 70 ms).
    pub silence_timeout: Duration,
    /// Longest a write may block (output buffer full).
    pub write_timeout: Duration,
    pub reopen: ReopenPolicy,
    /// Refuse to open when the device does not keep a setting. Only pseudo-terminals
    /// (tests) need `false`: they drop parity.
    pub require_exact: bool,
}

impl SerialConfig {
    /// 8N1 at `baud`, read timeout 10 ms, silence 100 ms, write timeout 50 ms, reopen
    /// every 500 ms, exact settings required.
    pub fn new(path: impl Into<String>, baud: u32) -> Self {
        Self {
            path: path.into(),
            baud,
            data_bits: DataBits::Eight,
            parity: Parity::None,
            stop_bits: StopBits::One,
            read_timeout: Duration::from_millis(10),
            silence_timeout: Duration::from_millis(100),
            write_timeout: Duration::from_millis(50),
            reopen: ReopenPolicy::Every(Duration::from_millis(500)),
            require_exact: true,
        }
    }

    /// SBUS: 100 000 baud, 8 data bits, even parity, 2 stop bits (the inversion is in
    /// hardware); frames every 7-14 ms, so silence after 50 ms.
    pub fn sbus(path: impl Into<String>) -> Self {
        Self {
            parity: Parity::Even,
            stop_bits: StopBits::Two,
            silence_timeout: Duration::from_millis(50),
            ..Self::new(path, 100_000)
        }
    }

    /// Checks the parameters before anything is opened.
    pub fn validate(&self) -> Result<()> {
        let bad = |param, detail: &str| Err(DriverError::invalid(&self.path, param, detail));
        if self.path.is_empty() {
            return bad("path", "empty device path");
        }
        if self.baud == 0 || self.baud > 20_000_000 {
            return bad("baud", "must be 1 ..= 20 000 000 bit/s");
        }
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        if !(1.0..=1000.0).contains(&ms(self.read_timeout)) {
            return bad("read_timeout", "must be 1 ms ..= 1 s");
        }
        if self.silence_timeout < self.read_timeout {
            return bad("silence_timeout", "must be at least read_timeout");
        }
        if self.write_timeout.is_zero() {
            return bad("write_timeout", "must be positive");
        }
        if let ReopenPolicy::Every(d) = self.reopen
            && d < Duration::from_millis(1)
        {
            return bad("reopen", "interval must be at least 1 ms");
        }
        Ok(())
    }
}

/// The settings the device reports after configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Applied {
    pub baud: u32,
    pub data_bits: DataBits,
    pub parity: Parity,
    pub stop_bits: StopBits,
}

/// The kernel's error counters of a real UART (`TIOCGICOUNT`); pseudo-terminals and
/// most USB adapters have none.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct UartCounters {
    /// The counters exist on this device.
    pub available: bool,
    /// Bytes with a framing error (wrong baud rate, missing inversion, noise).
    pub frame: u64,
    /// Bytes with a parity error.
    pub parity: u64,
    /// Bytes lost because the UART's FIFO overflowed (reader too slow at IRQ level).
    pub overrun: u64,
    /// Bytes lost because the tty buffer overflowed (reader too slow in user space).
    pub buf_overrun: u64,
    /// Break conditions (a line held low: an unplugged or non-inverted SBUS line).
    pub breaks: u64,
}

/// Counters of one serial link (reader and writer together).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct SerialStats {
    /// `frames_ok` counts chunks; `framing_errors` the UART's frame + parity errors.
    pub link: DriverStats,
    /// Reads that filled a whole chunk (more bytes were probably waiting: the reader
    /// runs behind the byte rate).
    pub full_reads: u64,
    /// Writes that completed.
    pub writes: u64,
    pub bytes_written: u64,
    /// `write(2)` calls that took fewer bytes than offered (continued, not an error).
    pub short_writes: u64,
    /// Writes abandoned at the write timeout.
    pub write_timeouts: u64,
    /// Writes refused because the link was down.
    pub writes_dropped: u64,
    pub uart: UartCounters,
}

/// Bytes of one read with their arrival time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SerialChunk {
    /// `CLOCK_MONOTONIC` ns right after `read(2)` returned.
    pub arrival_ns: u64,
    /// 1 ..= 64 bytes.
    pub frame: SerialFrame,
}

impl SerialChunk {
    pub fn bytes(&self) -> &[u8] {
        self.frame.bytes()
    }
}

/// Why the link went down.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LostCause {
    /// No byte for `silent_for_ns` (≥ the silence timeout). The device stays open.
    Silence { silent_for_ns: u64 },
    /// The tty hung up (unplugged, far end closed) or a read failed: the device was
    /// closed.
    HangUp(String),
}

/// What one [`SerialReader::read`] saw.
#[derive(Clone, Debug, PartialEq)]
pub enum ReadEvent {
    Data(SerialChunk),
    /// The read timeout passed without a byte.
    Idle {
        silent_for_ns: u64,
    },
    /// The link went down (reported once per episode).
    LinkLost(LostCause),
    /// The device was hung up and is closed; waiting for the next reopen attempt.
    Down {
        since_ns: u64,
    },
    /// The device was opened again after a hang-up.
    Reopened,
}

struct Port {
    generation: u64,
    port: Option<Arc<TTYPort>>,
}

struct Shared {
    cfg: SerialConfig,
    port: Mutex<Port>,
    stats: Mutex<SerialStats>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // a panic while holding these locks cannot leave them inconsistent (plain counters)
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// An open serial device, before splitting into its reader and writer.
pub struct SerialLink {
    shared: Arc<Shared>,
    applied: Applied,
    mismatches: Vec<String>,
}

fn serial_error(path: &str, e: serialport::Error) -> DriverError {
    use serialport::ErrorKind as S;
    let kind = match e.kind {
        // serialport reports EBUSY (TIOCEXCL) and a held flock as NoDevice
        S::NoDevice => ErrorKind::Busy(e.description),
        S::InvalidInput => ErrorKind::InvalidParam {
            param: "path",
            detail: e.description,
        },
        S::Io(std::io::ErrorKind::NotFound) => ErrorKind::Missing,
        S::Io(std::io::ErrorKind::PermissionDenied) => ErrorKind::PermissionDenied,
        S::Io(k) => ErrorKind::Io {
            op: "open",
            source: std::io::Error::new(k, e.description),
        },
        // a character device that is not a terminal (/dev/null, /dev/i2c-1): termios
        // fails with ENOTTY (glibc's and musl's texts)
        S::Unknown
            if e.description.contains("Not a typewriter")
                || e.description.contains("Not a tty") =>
        {
            not_a_serial_port("a character device that is not a terminal")
        }
        S::Unknown => ErrorKind::Config {
            setting: "termios",
            detail: e.description,
        },
    };
    DriverError::new(path, kind)
}

fn not_a_serial_port(what: &str) -> ErrorKind {
    ErrorKind::InvalidParam {
        param: "path",
        detail: format!(
            "{what}, not a serial port (a UART is /dev/ttyAMA*, /dev/ttyS*, /dev/ttyTHS*; USB /dev/ttyACM*, /dev/ttyUSB*)"
        ),
    }
}

/// Drops bytes with parity errors instead of reading them as 0x00 (see module doc).
fn ignore_parity_errors(path: &str, fd: i32) -> Result<()> {
    // SAFETY: termios2 is plain data; TCGETS2/TCSETS2 read/write exactly one of it.
    let mut t: libc::termios2 = unsafe { std::mem::zeroed() };
    if unsafe { libc::ioctl(fd, libc::TCGETS2, &mut t) } != 0 {
        return Err(DriverError::from_io(
            path,
            "TCGETS2",
            std::io::Error::last_os_error(),
        ));
    }
    t.c_iflag |= libc::IGNPAR | libc::INPCK;
    t.c_iflag &= !libc::PARMRK;
    if unsafe { libc::ioctl(fd, libc::TCSETS2, &t) } != 0 {
        return Err(DriverError::from_io(
            path,
            "TCSETS2",
            std::io::Error::last_os_error(),
        ));
    }
    Ok(())
}

fn open_port(cfg: &SerialConfig) -> Result<(TTYPort, Applied, Vec<String>)> {
    let path = cfg.path.as_str();
    // serialport's own NotFound is a string; ask the file system for a clear answer
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) => return Err(DriverError::from_io(path, "open", e)),
    };
    // a directory, a regular file or a FIFO is a wrong path, not a device to configure
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        let what = if t.is_dir() {
            Some("a directory")
        } else if t.is_fifo() {
            Some("a FIFO")
        } else if t.is_socket() {
            Some("a socket")
        } else if t.is_file() {
            Some("a regular file")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(DriverError::new(path, not_a_serial_port(what)));
        }
    }
    let port = serialport::new(path, cfg.baud)
        .data_bits(cfg.data_bits)
        .parity(cfg.parity)
        .stop_bits(cfg.stop_bits)
        .flow_control(serialport::FlowControl::None)
        .timeout(cfg.read_timeout)
        .open_native()
        .map_err(|e| serial_error(path, e))?;
    if cfg.parity != Parity::None {
        ignore_parity_errors(path, port.as_raw_fd())?;
    }
    let read = |what: &'static str, e: serialport::Error| {
        DriverError::new(
            path,
            ErrorKind::Config {
                setting: what,
                detail: format!("cannot read it back: {}", e.description),
            },
        )
    };
    let applied = Applied {
        baud: port.baud_rate().map_err(|e| read("baud", e))?,
        data_bits: port.data_bits().map_err(|e| read("data bits", e))?,
        parity: port.parity().map_err(|e| read("parity", e))?,
        stop_bits: port.stop_bits().map_err(|e| read("stop bits", e))?,
    };
    let mut mismatches = Vec::new();
    if applied.baud != cfg.baud {
        mismatches.push((
            "baud",
            format!("asked {}, the device keeps {}", cfg.baud, applied.baud),
        ));
    }
    if applied.data_bits != cfg.data_bits {
        mismatches.push((
            "data bits",
            format!(
                "asked {:?}, the device keeps {:?}",
                cfg.data_bits, applied.data_bits
            ),
        ));
    }
    if applied.parity != cfg.parity {
        mismatches.push((
            "parity",
            format!(
                "asked {:?}, the device keeps {:?}",
                cfg.parity, applied.parity
            ),
        ));
    }
    if applied.stop_bits != cfg.stop_bits {
        mismatches.push((
            "stop bits",
            format!(
                "asked {:?}, the device keeps {:?}",
                cfg.stop_bits, applied.stop_bits
            ),
        ));
    }
    if cfg.require_exact
        && let Some((setting, detail)) = mismatches.first()
    {
        return Err(DriverError::new(
            path,
            ErrorKind::Config {
                setting,
                detail: format!(
                    "{detail} (a pseudo-terminal drops parity: set require_exact = false only for tests)"
                ),
            },
        ));
    }
    // bytes received before the settings applied may be garbled
    port.clear(serialport::ClearBuffer::Input)
        .map_err(|e| read("input buffer", e))?;
    let mismatches = mismatches
        .into_iter()
        .map(|(s, d)| format!("{s}: {d}"))
        .collect();
    Ok((port, applied, mismatches))
}

impl SerialLink {
    /// Opens and configures the device (see the module doc). Errors name the device:
    /// missing, permission denied, busy (held by another process), a setting refused.
    pub fn open(cfg: SerialConfig) -> Result<Self> {
        cfg.validate()?;
        let (port, applied, mismatches) = open_port(&cfg)?;
        let stats = SerialStats {
            link: DriverStats {
                link_up: true,
                ..DriverStats::default()
            },
            ..SerialStats::default()
        };
        Ok(Self {
            shared: Arc::new(Shared {
                cfg,
                port: Mutex::new(Port {
                    generation: 0,
                    port: Some(Arc::new(port)),
                }),
                stats: Mutex::new(stats),
            }),
            applied,
            mismatches,
        })
    }

    /// The settings read back from the device.
    pub fn applied(&self) -> Applied {
        self.applied
    }

    /// Settings the device did not keep, as `setting: asked X, the device keeps Y`
    /// (always empty with `require_exact`).
    pub fn mismatches(&self) -> &[String] {
        &self.mismatches
    }

    /// The reader (for the source thread) and the writer (for the sink).
    pub fn split(self) -> (SerialReader, SerialWriter) {
        let now = monotonic_ns();
        let (generation, port) = {
            let p = lock(&self.shared.port);
            (p.generation, p.port.clone())
        };
        let reader = SerialReader {
            shared: self.shared.clone(),
            port: port.clone(),
            generation,
            last_arrival_ns: now,
            silent: false,
            down_since_ns: None,
            next_reopen_ns: 0,
            buf: [0; CHUNK],
        };
        let writer = SerialWriter {
            shared: self.shared,
            port,
            generation,
        };
        (reader, writer)
    }
}

fn errno_of(e: &std::io::Error) -> i32 {
    e.raw_os_error().unwrap_or(0)
}

/// `poll(2)` on one descriptor; `Ok(revents)` (0 on timeout), `Err` on EINTR or failure.
fn poll_one(fd: i32, events: i16, timeout: Duration) -> std::io::Result<i16> {
    let mut p = libc::pollfd {
        fd,
        events,
        revents: 0,
    };
    // rounded up: a wait shorter than 1 ms must not become a non-blocking poll in a loop
    let ms = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd, count 1.
    let r = unsafe { libc::poll(&mut p, 1, ms) };
    if r < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(if r == 0 { 0 } else { p.revents })
}

/// The reading half: one thread calls [`SerialReader::read`] in a loop.
pub struct SerialReader {
    shared: Arc<Shared>,
    port: Option<Arc<TTYPort>>,
    generation: u64,
    last_arrival_ns: u64,
    silent: bool,
    down_since_ns: Option<u64>,
    next_reopen_ns: u64,
    buf: [u8; CHUNK],
}

impl SerialReader {
    pub fn device(&self) -> &str {
        &self.shared.cfg.path
    }

    pub fn config(&self) -> &SerialConfig {
        &self.shared.cfg
    }

    /// A copy of the counters (with the UART's error counters read now, where the
    /// device has them).
    pub fn stats(&self) -> SerialStats {
        let uart = self
            .port
            .as_ref()
            .and_then(|p| uart_counters(p.as_raw_fd()));
        let mut s = lock(&self.shared.stats);
        if let Some(u) = uart {
            s.uart = u;
            s.link.framing_errors = u.frame + u.parity;
        }
        *s
    }

    fn stats_mut(&self) -> MutexGuard<'_, SerialStats> {
        lock(&self.shared.stats)
    }

    /// Waits at most the read timeout for bytes (or, while down, until the next
    /// reopen attempt) and reports what happened. Never panics; never busy-waits.
    pub fn read(&mut self) -> ReadEvent {
        self.read_within(self.shared.cfg.read_timeout)
    }

    /// Like [`SerialReader::read`], waiting at most `max_wait` (and never longer than
    /// the read timeout): a source that holds bytes back until its next publication
    /// wakes in time for it.
    pub fn read_within(&mut self, max_wait: Duration) -> ReadEvent {
        let cfg_timeout = self.shared.cfg.read_timeout.min(max_wait);
        let Some(port) = self.port.clone() else {
            return self.while_down();
        };
        let fd = port.as_raw_fd();
        let revents = match poll_one(fd, libc::POLLIN, cfg_timeout) {
            Ok(r) => r,
            Err(e) if errno_of(&e) == libc::EINTR => return self.idle(monotonic_ns()),
            Err(e) => return self.hang_up(format!("poll failed: {e}")),
        };
        if revents == 0 {
            self.stats_mut().link.timeouts += 1;
            return self.idle(monotonic_ns());
        }
        if revents & libc::POLLIN == 0 {
            return self.hang_up(format!("poll reported {}", describe_revents(revents)));
        }
        // SAFETY: buf is valid for CHUNK bytes; fd is open while `port` is held.
        let n = unsafe { libc::read(fd, self.buf.as_mut_ptr().cast(), CHUNK) };
        let now = monotonic_ns();
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return match errno_of(&e) {
                libc::EINTR | libc::EAGAIN => self.idle(now),
                _ => self.hang_up(format!("read failed: {e}")),
            };
        }
        if n == 0 {
            // raw mode with VMIN = 1: a zero-length read only happens after a hang-up
            return self
                .hang_up("the tty hung up (end of file: unplugged, or the far end closed)".into());
        }
        let n = n as usize;
        let frame = SerialFrame::from_bytes(&self.buf[..n]).unwrap_or_default();
        {
            let mut s = self.stats_mut();
            s.link.frames_ok += 1;
            s.link.bytes += n as u64;
            s.link.arrival(now, self.last_arrival_ns);
            s.link.link_up = true;
            if n == CHUNK {
                s.full_reads += 1;
            }
        }
        self.last_arrival_ns = now;
        self.silent = false;
        ReadEvent::Data(SerialChunk {
            arrival_ns: now,
            frame,
        })
    }

    fn idle(&mut self, now: u64) -> ReadEvent {
        let silent_for_ns = now.saturating_sub(self.last_arrival_ns);
        if !self.silent && silent_for_ns >= self.shared.cfg.silence_timeout.as_nanos() as u64 {
            self.silent = true;
            let mut s = self.stats_mut();
            s.link.link_lost += 1;
            s.link.link_up = false;
            s.link.longest_silence_ns = s.link.longest_silence_ns.max(silent_for_ns);
            return ReadEvent::LinkLost(LostCause::Silence { silent_for_ns });
        }
        ReadEvent::Idle { silent_for_ns }
    }

    fn hang_up(&mut self, why: String) -> ReadEvent {
        let now = monotonic_ns();
        self.port = None;
        {
            let mut p = lock(&self.shared.port);
            p.port = None;
            p.generation += 1;
            self.generation = p.generation;
        }
        {
            let mut s = self.stats_mut();
            // one event per episode: a silence already counted it
            if !self.silent {
                s.link.link_lost += 1;
            }
            s.link.link_up = false;
        }
        self.silent = true;
        self.down_since_ns = Some(now);
        self.next_reopen_ns = match self.shared.cfg.reopen {
            ReopenPolicy::Every(d) => now.saturating_add(d.as_nanos() as u64),
            ReopenPolicy::Never => u64::MAX,
        };
        ReadEvent::LinkLost(LostCause::HangUp(why))
    }

    fn while_down(&mut self) -> ReadEvent {
        let since_ns = self.down_since_ns.unwrap_or(0);
        let now = monotonic_ns();
        if now >= self.next_reopen_ns {
            match open_port(&self.shared.cfg) {
                Ok((port, _, _)) => {
                    let port = Arc::new(port);
                    {
                        let mut p = lock(&self.shared.port);
                        p.port = Some(port.clone());
                        p.generation += 1;
                        self.generation = p.generation;
                    }
                    self.port = Some(port);
                    self.down_since_ns = None;
                    self.silent = false;
                    self.last_arrival_ns = monotonic_ns();
                    let mut s = self.stats_mut();
                    s.link.reopens += 1;
                    s.link.link_up = true;
                    return ReadEvent::Reopened;
                }
                Err(_) => {
                    self.stats_mut().link.reopen_failures += 1;
                    if let ReopenPolicy::Every(d) = self.shared.cfg.reopen {
                        self.next_reopen_ns = now.saturating_add(d.as_nanos() as u64);
                    }
                }
            }
        }
        // wait one read timeout, or less if the next attempt is due sooner
        let wait = Duration::from_nanos(self.next_reopen_ns.saturating_sub(now))
            .min(self.shared.cfg.read_timeout);
        std::thread::sleep(wait);
        ReadEvent::Down { since_ns }
    }
}

fn describe_revents(r: i16) -> String {
    let mut v = Vec::new();
    for (bit, name) in [
        (libc::POLLHUP, "POLLHUP (hang-up)"),
        (libc::POLLERR, "POLLERR"),
        (libc::POLLNVAL, "POLLNVAL (descriptor closed)"),
    ] {
        if r & bit != 0 {
            v.push(name);
        }
    }
    if v.is_empty() {
        format!("events {r:#x}")
    } else {
        v.join(", ")
    }
}

/// Linux `struct serial_icounter_struct` (linux/serial.h).
#[repr(C)]
#[derive(Default)]
struct SerialIcounter {
    cts: libc::c_int,
    dsr: libc::c_int,
    rng: libc::c_int,
    dcd: libc::c_int,
    rx: libc::c_int,
    tx: libc::c_int,
    frame: libc::c_int,
    overrun: libc::c_int,
    parity: libc::c_int,
    brk: libc::c_int,
    buf_overrun: libc::c_int,
    reserved: [libc::c_int; 9],
}

/// The UART's error counters, `None` where the device has none (pty, most USB).
fn uart_counters(fd: i32) -> Option<UartCounters> {
    let mut c = SerialIcounter::default();
    // SAFETY: TIOCGICOUNT writes one serial_icounter_struct.
    let r = unsafe { libc::ioctl(fd, libc::TIOCGICOUNT, &mut c) };
    if r != 0 {
        return None;
    }
    let u = |v: libc::c_int| u64::try_from(v).unwrap_or(0);
    Some(UartCounters {
        available: true,
        frame: u(c.frame),
        parity: u(c.parity),
        overrun: u(c.overrun),
        buf_overrun: u(c.buf_overrun),
        breaks: u(c.brk),
    })
}

/// The writing half, for the sink that drains a wire to the device.
pub struct SerialWriter {
    shared: Arc<Shared>,
    port: Option<Arc<TTYPort>>,
    generation: u64,
}

impl SerialWriter {
    pub fn device(&self) -> &str {
        &self.shared.cfg.path
    }

    /// Writes all of `bytes` or fails: link down (hung up, not yet reopened), write
    /// timeout (output buffer full for longer than `write_timeout`), or an OS error.
    /// After a timeout part of the bytes may have been sent; the far end's decoder
    /// resynchronises.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        let path = self.shared.cfg.path.clone();
        {
            let p = lock(&self.shared.port);
            if p.generation != self.generation {
                self.generation = p.generation;
                self.port = p.port.clone();
            }
        }
        let Some(port) = self.port.clone() else {
            lock(&self.shared.stats).writes_dropped += 1;
            return Err(DriverError::new(
                path,
                ErrorKind::LinkLost("device closed after a hang-up; waiting for reopen".into()),
            ));
        };
        let fd = port.as_raw_fd();
        let timeout = self.shared.cfg.write_timeout;
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        let mut rest = bytes;
        while !rest.is_empty() {
            let left = Duration::from_nanos(deadline.saturating_sub(monotonic_ns()));
            let revents = match poll_one(fd, libc::POLLOUT, left) {
                Ok(r) => r,
                Err(e) if errno_of(&e) == libc::EINTR => continue,
                Err(e) => return Err(DriverError::from_io(path, "poll", e)),
            };
            if revents == 0 {
                lock(&self.shared.stats).write_timeouts += 1;
                return Err(DriverError::new(
                    path,
                    ErrorKind::WriteTimeout(timeout.as_millis() as u64),
                ));
            }
            if revents & libc::POLLOUT == 0 {
                lock(&self.shared.stats).writes_dropped += 1;
                return Err(DriverError::new(
                    path,
                    ErrorKind::LinkLost(describe_revents(revents)),
                ));
            }
            // SAFETY: `rest` is valid for rest.len() bytes; fd is open while `port` is held.
            let n = unsafe { libc::write(fd, rest.as_ptr().cast(), rest.len()) };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                match errno_of(&e) {
                    libc::EINTR | libc::EAGAIN => continue,
                    libc::EIO | libc::ENXIO | libc::ENODEV | libc::EPIPE => {
                        lock(&self.shared.stats).writes_dropped += 1;
                        return Err(DriverError::new(
                            path,
                            ErrorKind::LinkLost(format!("write failed: {e}")),
                        ));
                    }
                    _ => return Err(DriverError::from_io(path, "write", e)),
                }
            }
            let n = n as usize;
            if n < rest.len() {
                lock(&self.shared.stats).short_writes += 1;
            }
            rest = &rest[n.min(rest.len())..];
        }
        let mut s = lock(&self.shared.stats);
        s.writes += 1;
        s.bytes_written += bytes.len() as u64;
        Ok(())
    }
}
