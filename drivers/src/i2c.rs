//! What the I2C sensor drivers share: opening a Linux bus with a clear error, the error
//! type naming the device and what failed, register helpers over the embedded-hal 1.0
//! [`I2c`] trait, and [`LoggingI2c`], a wrapper that records every transfer (for bring-up,
//! and to replay a real session in tests: [`format_log`] / [`parse_log`]).
//!
//! The drivers only use `write` (register writes) and `write_read` (a register address,
//! repeated start, then the bytes), so a recording replays one-to-one as
//! `embedded_hal_mock::eh1::i2c::Transaction::{write, write_read}`.

use crate::stats::DriverStats;
use embedded_hal::i2c::{Error as _, ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};
use std::path::{Path, PathBuf};

/// An I2C sensor failed. Every message names the chip, its bus address and the step.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum I2cDeviceError {
    #[error("I2C bus {path}: {reason}")]
    Open { path: PathBuf, reason: String },
    #[error("{device} at I2C address {address:#04x}: {op} failed: {}", kind_text(*kind))]
    Bus {
        device: &'static str,
        address: u8,
        op: &'static str,
        kind: ErrorKind,
    },
    #[error(
        "{device} at I2C address {address:#04x}: WHO_AM_I (register {register:#04x}) reads \
         {value:#04x}, expected {expected}{}", wrong_chip_hint(*value)
    )]
    WrongChip {
        device: &'static str,
        address: u8,
        register: u8,
        value: u8,
        expected: &'static str,
    },
    #[error(
        "{device} at I2C address {address:#04x}: register {register:#04x} reads back \
         {read:#04x} after writing {wrote:#04x}"
    )]
    ConfigMismatch {
        device: &'static str,
        address: u8,
        register: u8,
        wrote: u8,
        read: u8,
    },
}

fn wrong_chip_hint(value: u8) -> &'static str {
    match value {
        0x00 | 0xFF => " (nothing drives the bus there: check wiring, power and pull-ups)",
        _ => " (another chip at this address?)",
    }
}

/// Short text of an embedded-hal error kind, also the recording's error token.
pub fn kind_text(kind: ErrorKind) -> &'static str {
    match kind {
        ErrorKind::Bus => "bus",
        ErrorKind::ArbitrationLoss => "arbitration",
        ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address) => "nack-address",
        ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data) => "nack-data",
        ErrorKind::NoAcknowledge(_) => "nack",
        ErrorKind::Overrun => "overrun",
        _ => "other",
    }
}

fn kind_from_text(s: &str) -> Option<ErrorKind> {
    Some(match s {
        "bus" => ErrorKind::Bus,
        "arbitration" => ErrorKind::ArbitrationLoss,
        "nack-address" => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address),
        "nack-data" => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data),
        "nack" => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Unknown),
        "overrun" => ErrorKind::Overrun,
        "other" => ErrorKind::Other,
        _ => return None,
    })
}

/// Opens a Linux I2C bus (`/dev/i2c-1` on a Raspberry Pi's GPIO header) through
/// `linux-embedded-hal`. Several drivers may each open the same bus: every transfer sets
/// its slave address.
pub fn open_bus(path: impl AsRef<Path>) -> Result<linux_embedded_hal::I2cdev, I2cDeviceError> {
    let path = path.as_ref();
    let err = |reason: String| I2cDeviceError::Open {
        path: path.to_path_buf(),
        reason,
    };
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(err(
                "no such bus (Raspberry Pi: `dtparam=i2c_arm=on` in config.txt, then \
                 `modprobe i2c-dev`; `ls /dev/i2c-*` lists the buses)"
                    .into(),
            ));
        }
        Err(e) => return Err(err(e.to_string())),
        Ok(m) => {
            use std::os::unix::fs::FileTypeExt;
            if !m.file_type().is_char_device() {
                return Err(err(
                    "not a device, not an I2C bus (the buses are /dev/i2c-N)".into(),
                ));
            }
        }
    }
    linux_embedded_hal::I2cdev::new(path).map_err(|e| {
        let text = e.to_string();
        if text.contains("ermission") {
            err(format!("{text} (add the user to the `i2c` group)"))
        } else if text.contains("ENOTTY") {
            err(format!(
                "a device that is not an I2C bus ({text}; the buses are /dev/i2c-N)"
            ))
        } else {
            err(text)
        }
    })
}

/// Register access for one chip on a bus, counting failed transfers.
pub(crate) struct Regs<I> {
    pub(crate) i2c: I,
    pub(crate) device: &'static str,
    pub(crate) address: u8,
    pub(crate) counters: DriverStats,
}

impl<I: I2c> Regs<I> {
    fn bus_error(&mut self, op: &'static str, e: I::Error) -> I2cDeviceError {
        self.counters.bus_errors += 1;
        I2cDeviceError::Bus {
            device: self.device,
            address: self.address,
            op,
            kind: e.kind(),
        }
    }

    /// Writes one register.
    pub(crate) fn write(
        &mut self,
        reg: u8,
        value: u8,
        op: &'static str,
    ) -> Result<(), I2cDeviceError> {
        let addr = self.address;
        self.i2c
            .write(addr, &[reg, value])
            .map_err(|e| self.bus_error(op, e))
    }

    /// Reads `buf.len()` bytes from `sub_address` on (the chip's auto-increment must be on,
    /// or the sub-address must carry it).
    pub(crate) fn read(
        &mut self,
        sub_address: u8,
        buf: &mut [u8],
        op: &'static str,
    ) -> Result<(), I2cDeviceError> {
        let addr = self.address;
        self.i2c
            .write_read(addr, &[sub_address], buf)
            .map_err(|e| self.bus_error(op, e))
    }

    pub(crate) fn read_u8(&mut self, reg: u8, op: &'static str) -> Result<u8, I2cDeviceError> {
        let mut b = [0u8];
        self.read(reg, &mut b, op)?;
        Ok(b[0])
    }

    /// Reads WHO_AM_I and returns it, or `WrongChip` if it is none of `accept`.
    pub(crate) fn identify(
        &mut self,
        register: u8,
        accept: &[u8],
        expected: &'static str,
    ) -> Result<u8, I2cDeviceError> {
        let value = self.read_u8(register, "reading WHO_AM_I")?;
        if accept.contains(&value) {
            Ok(value)
        } else {
            Err(I2cDeviceError::WrongChip {
                device: self.device,
                address: self.address,
                register,
                value,
                expected,
            })
        }
    }

    /// Checks that `first..first + wrote.len()` read back as written (`sub_address` is
    /// `first` with the chip's auto-increment flag, if it needs one).
    pub(crate) fn verify(
        &mut self,
        first: u8,
        sub_address: u8,
        wrote: &[u8],
    ) -> Result<(), I2cDeviceError> {
        let mut back = [0u8; 8];
        let back = &mut back[..wrote.len()];
        self.read(sub_address, back, "reading back the configuration")?;
        for (i, (&w, &r)) in wrote.iter().zip(back.iter()).enumerate() {
            if w != r {
                return Err(I2cDeviceError::ConfigMismatch {
                    device: self.device,
                    address: self.address,
                    register: first + i as u8,
                    wrote: w,
                    read: r,
                });
            }
        }
        Ok(())
    }
}

/// Little-endian signed 16-bit words from `bytes` (ST's OUT registers: low byte first).
pub(crate) fn words<const N: usize>(bytes: &[u8]) -> [i16; N] {
    let mut out = [0i16; N];
    for (o, c) in out.iter_mut().zip(bytes.chunks_exact(2)) {
        *o = i16::from_le_bytes([c[0], c[1]]);
    }
    out
}

/// Which call a recorded transfer was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordKind {
    Write,
    Read,
    WriteRead,
}

/// One recorded transfer. For a failed read the `read` bytes are zeros of the requested
/// length (what the buffer holds is unspecified).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct I2cRecord {
    pub kind: RecordKind,
    pub address: u8,
    pub write: Vec<u8>,
    pub read: Vec<u8>,
    pub error: Option<ErrorKind>,
}

/// Wraps an [`I2c`] bus and records every transfer, up to `limit` records (later ones
/// are counted in [`LoggingI2c::lost`], so a long session cannot eat memory).
pub struct LoggingI2c<I> {
    inner: I,
    records: Vec<I2cRecord>,
    limit: usize,
    lost: u64,
}

impl<I> LoggingI2c<I> {
    pub fn new(inner: I, limit: usize) -> Self {
        Self {
            inner,
            records: Vec::new(),
            limit,
            lost: 0,
        }
    }

    pub fn records(&self) -> &[I2cRecord] {
        &self.records
    }

    /// Records that did not fit within the limit.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    pub fn into_parts(self) -> (I, Vec<I2cRecord>) {
        (self.inner, self.records)
    }

    fn push(&mut self, r: I2cRecord) {
        if self.records.len() < self.limit {
            self.records.push(r);
        } else {
            self.lost += 1;
        }
    }
}

impl<I: I2c> ErrorType for LoggingI2c<I> {
    type Error = I::Error;
}

impl<I: I2c> I2c for LoggingI2c<I> {
    fn read(&mut self, address: u8, read: &mut [u8]) -> Result<(), Self::Error> {
        let r = self.inner.read(address, read);
        self.push(I2cRecord {
            kind: RecordKind::Read,
            address,
            write: Vec::new(),
            read: if r.is_ok() {
                read.to_vec()
            } else {
                vec![0; read.len()]
            },
            error: r.as_ref().err().map(|e| e.kind()),
        });
        r
    }

    fn write(&mut self, address: u8, write: &[u8]) -> Result<(), Self::Error> {
        let r = self.inner.write(address, write);
        self.push(I2cRecord {
            kind: RecordKind::Write,
            address,
            write: write.to_vec(),
            read: Vec::new(),
            error: r.as_ref().err().map(|e| e.kind()),
        });
        r
    }

    fn write_read(
        &mut self,
        address: u8,
        write: &[u8],
        read: &mut [u8],
    ) -> Result<(), Self::Error> {
        let r = self.inner.write_read(address, write, read);
        self.push(I2cRecord {
            kind: RecordKind::WriteRead,
            address,
            write: write.to_vec(),
            read: if r.is_ok() {
                read.to_vec()
            } else {
                vec![0; read.len()]
            },
            error: r.as_ref().err().map(|e| e.kind()),
        });
        r
    }

    /// Forwarded as one transaction; recorded as one record per operation (the grouping
    /// is lost: the drivers here never use it).
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        let r = self.inner.transaction(address, operations);
        let error = r.as_ref().err().map(|e| e.kind());
        for op in operations.iter() {
            let rec = match op {
                Operation::Write(w) => I2cRecord {
                    kind: RecordKind::Write,
                    address,
                    write: w.to_vec(),
                    read: Vec::new(),
                    error,
                },
                Operation::Read(b) => I2cRecord {
                    kind: RecordKind::Read,
                    address,
                    write: Vec::new(),
                    read: if error.is_none() {
                        b.to_vec()
                    } else {
                        vec![0; b.len()]
                    },
                    error,
                },
            };
            self.push(rec);
        }
        r
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!(" {b:02x}")).collect()
}

/// The recording as text, one transfer a line (hex bytes; `#` starts a comment):
///
/// ```text
/// w 6b 12 44          # write: address, then the bytes written
/// wr 6b 0f -> 69      # write_read: bytes written, then the bytes read
/// r 6b -> 01 02       # read
/// wr 6b 1e -> 00 ! nack-address   # failed: requested length as zeros, error kind
/// ```
pub fn format_log(records: &[I2cRecord]) -> String {
    let mut s = String::new();
    for r in records {
        let head = match r.kind {
            RecordKind::Write => format!("w {:02x}{}", r.address, hex(&r.write)),
            RecordKind::Read => format!("r {:02x} ->{}", r.address, hex(&r.read)),
            RecordKind::WriteRead => {
                format!("wr {:02x}{} ->{}", r.address, hex(&r.write), hex(&r.read))
            }
        };
        s.push_str(&head);
        if let Some(k) = r.error {
            s.push_str(" ! ");
            s.push_str(kind_text(k));
        }
        s.push('\n');
    }
    s
}

/// A line of a recording that is not in [`format_log`]'s format.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("I2C recording line {line}: {message}")]
pub struct LogParseError {
    pub line: usize,
    pub message: String,
}

/// Reads a recording written by [`format_log`] (or by hand in that format).
pub fn parse_log(text: &str) -> Result<Vec<I2cRecord>, LogParseError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fail = |message: String| LogParseError {
            line: i + 1,
            message,
        };
        let (body, error) = match line.split_once('!') {
            Some((b, e)) => {
                let e = e.trim();
                let k =
                    kind_from_text(e).ok_or_else(|| fail(format!("unknown error kind `{e}`")))?;
                (b.trim(), Some(k))
            }
            None => (line, None),
        };
        let (left, right) = match body.split_once("->") {
            Some((l, r)) => (l.trim(), Some(r.trim())),
            None => (body, None),
        };
        let mut tok = left.split_whitespace();
        let kind = match tok.next() {
            Some("w") => RecordKind::Write,
            Some("r") => RecordKind::Read,
            Some("wr") => RecordKind::WriteRead,
            other => return Err(fail(format!("expected w, r or wr, found {other:?}"))),
        };
        let byte = |t: &str| {
            u8::from_str_radix(t, 16).map_err(|_| fail(format!("`{t}` is not a hex byte")))
        };
        let address = byte(tok.next().ok_or_else(|| fail("no address".into()))?)?;
        if address > 0x7F {
            return Err(fail(format!(
                "address {address:#04x} is not a 7-bit address"
            )));
        }
        let write = tok.map(byte).collect::<Result<Vec<u8>, _>>()?;
        let read = match right {
            Some(r) => r
                .split_whitespace()
                .map(byte)
                .collect::<Result<Vec<u8>, _>>()?,
            None => Vec::new(),
        };
        let shape_ok = match kind {
            RecordKind::Write => right.is_none() && !write.is_empty(),
            RecordKind::Read => right.is_some() && write.is_empty() && !read.is_empty(),
            RecordKind::WriteRead => right.is_some() && !write.is_empty() && !read.is_empty(),
        };
        if !shape_ok {
            return Err(fail(format!(
                "`{line}` does not have the bytes a {kind:?} needs"
            )));
        }
        out.push(I2cRecord {
            kind,
            address,
            write,
            read,
            error,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_a_missing_bus_names_it_and_says_how_to_enable_it() {
        // There is no I2C bus on this machine (no /dev/i2c-*, no i2c-stub).
        let err = open_bus("/dev/i2c-1").err().expect("an I2C bus here?");
        let msg = err.to_string();
        assert!(msg.starts_with("I2C bus /dev/i2c-1: no such bus"), "{msg}");
        assert!(msg.contains("dtparam=i2c_arm=on"), "{msg}");
        // A path that exists but is not an I2C adapter: the ioctl fails, still named.
        let err = open_bus("/dev/null")
            .err()
            .expect("/dev/null is no I2C bus");
        assert!(err.to_string().starts_with("I2C bus /dev/null: "), "{err}");
    }

    #[test]
    fn recordings_round_trip_through_text() {
        let recs = vec![
            I2cRecord {
                kind: RecordKind::Write,
                address: 0x6b,
                write: vec![0x12, 0x44],
                read: vec![],
                error: None,
            },
            I2cRecord {
                kind: RecordKind::WriteRead,
                address: 0x6b,
                write: vec![0x0f],
                read: vec![0x69],
                error: None,
            },
            I2cRecord {
                kind: RecordKind::Read,
                address: 0x1e,
                write: vec![],
                read: vec![0, 0],
                error: Some(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)),
            },
        ];
        let text = format_log(&recs);
        assert_eq!(
            text,
            "w 6b 12 44\nwr 6b 0f -> 69\nr 1e -> 00 00 ! nack-address\n"
        );
        assert_eq!(parse_log(&text).unwrap(), recs);
        // Comments and blank lines are skipped.
        let commented = format!("# bring-up\n\n{text}  # end\n");
        assert_eq!(parse_log(&commented).unwrap(), recs);
    }

    #[test]
    fn malformed_recordings_name_the_line() {
        for (text, line, needle) in [
            ("w 6b 12 44\nx 6b 00\n", 2, "expected w, r or wr"),
            ("wr 6b 0f ->\n", 1, "does not have the bytes"),
            ("w 6b 1g\n", 1, "`1g` is not a hex byte"),
            ("w 80 00\n", 1, "not a 7-bit address"),
            (
                "wr 6b 0f -> 69 ! melted\n",
                1,
                "unknown error kind `melted`",
            ),
        ] {
            let e = parse_log(text).unwrap_err();
            assert_eq!(e.line, line, "{text}");
            assert!(e.message.contains(needle), "{e}");
        }
    }

    #[test]
    fn little_endian_words() {
        assert_eq!(
            words::<3>(&[0x34, 0x12, 0xff, 0xff, 0x00, 0x80]),
            [0x1234, -1, i16::MIN]
        );
    }
}
