//! `serial_link` and `sbus_uart`: a serial port as a driver node, bytes both ways.
//!
//! * **Up** (`rx`): the reader thread reads what arrives ([`crate::serial`]: 1..64
//!   bytes per `read(2)`, stamped) into a bounded backlog and publishes it as
//!   [`SerialFrame`]s of at most 64 bytes, **at most one per period** of the node (its
//!   `rate`), stamped with the tick of publication (at most one period after the
//!   bytes arrived). Bytes are never dropped for being early: they wait for the next
//!   window. Since a block release reads only the latest sample, the decoder must run
//!   at the node's rate or faster (the graph checker refuses a slower one: `rx` is a
//!   stream), and then sees every chunk exactly once, in real time and on replay. The
//!   byte rate the node carries is at most 64 · rate B/s; a backlog beyond 4096 bytes
//!   (the graph falls behind the device) is dropped and counted (`rx_overflow`).
//!   Bytes arriving before tick 0 are discarded.
//! * **Silence and hang-up**: nothing is published while no bytes arrive, so the
//!   decoders' timeouts see a stale input and take the safe path (`link_mode` makes
//!   the cyber-pilot manual; the mixer hands control back to the pilot, 3.2.6). A
//!   hang-up (unplugged adapter, EIO) closes the device and reopens the same path at
//!   the `reopen` interval; each episode counts once in `link_lost`.
//! * **Down** (`tx`): the writer thread sleeps until the next publication tick of the
//!   wire's producer, takes the sample published there (if new) and writes it whole
//!   within `write_timeout`; while the link is down writes are refused and counted.
//!
//! `sbus_uart` is the same driver with SBUS's framing fixed: 100 000 baud, 8 data
//! bits, even parity, 2 stop bits (the inversion is hardware), silence after 50 ms.

use super::{device_error, hex, param_error, probe_error, seconds};
use crate::serial::{
    DataBits, Parity, ReadEvent, ReopenPolicy, SerialConfig, SerialLink, SerialReader, SerialStats,
    SerialWriter, StopBits,
};
use dart_framework::block::Counter;
use dart_framework::driver::{
    DeviceError, Driver, DriverIn, DriverIo, DriverOut, Probe, ProbeStatus,
};
use dart_framework::msg::{Health, SerialFrame};
use dart_framework::param::ParamError;
use dart_framework::{DriverSpec, In, Out, ParamKind, ParamSpec, Params, RateSpec};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Most bytes held back for publication; more are dropped (`rx_overflow`).
pub const BACKLOG: usize = 4096;

const TX: In<SerialFrame> = In::new(0, "tx", "bytes written to the device (each sample whole)");
const RX: Out<SerialFrame> = Out::new(
    0,
    "rx",
    "bytes received, at most 64 per sample and one sample per period",
);
const LINK_LOST: Counter = Counter::new(
    0,
    "link_lost",
    "link-lost episodes: no byte for silence_timeout, or a hang-up (EIO, unplugged)",
);
const REOPENS: Counter = Counter::new(1, "reopens", "successful reopens after a hang-up");
const RX_OVERFLOW: Counter = Counter::new(
    2,
    "rx_overflow",
    "bytes dropped: more than 4096 waited for publication (the graph reads slower than the device sends)",
);
const UART_ERRORS: Counter = Counter::new(
    3,
    "uart_errors",
    "bytes with a framing or parity error (the UART's own counters; none on pseudo-terminals and most USB adapters)",
);
const UART_OVERRUNS: Counter = Counter::new(
    4,
    "uart_overruns",
    "bytes lost to a UART FIFO or tty buffer overrun",
);
const TX_DROPPED: Counter = Counter::new(
    5,
    "tx_dropped",
    "samples not written: link down, or the write failed",
);
const TX_TIMEOUTS: Counter = Counter::new(
    6,
    "tx_timeouts",
    "writes abandoned at write_timeout (output buffer full)",
);
const REOPEN_FAILURES: Counter = Counter::new(7, "reopen_failures", "reopen attempts that failed");
const HEALTH: Out<Health> = Out::health(
    1,
    &[
        LINK_LOST.spec(),
        REOPENS.spec(),
        RX_OVERFLOW.spec(),
        UART_ERRORS.spec(),
        UART_OVERRUNS.spec(),
        TX_DROPPED.spec(),
        TX_TIMEOUTS.spec(),
        REOPEN_FAILURES.spec(),
    ],
);

const PATH: ParamSpec = ParamSpec::new("path", ParamKind::Str { choices: &[] }, "1").doc(
    "device: /dev/ttyAMA0 (Pi UART), /dev/ttyTHS1 (Jetson), /dev/ttyACM0 (Teensy USB), /dev/serial/by-id/...",
);
const SILENCE_TIMEOUT: ParamSpec = ParamSpec::new(
    "silence_timeout",
    ParamKind::Float {
        min: 0.001,
        max: 60.0,
    },
    "s",
)
.doc("no byte for this long is a link loss (three frame periods of the far end or more)");
const READ_TIMEOUT: ParamSpec = ParamSpec::new(
    "read_timeout",
    ParamKind::Float {
        min: 0.001,
        max: 1.0,
    },
    "s",
)
.default("0.01")
.doc("longest wait of one read (also how late a silence is noticed)");
const WRITE_TIMEOUT: ParamSpec = ParamSpec::new(
    "write_timeout",
    ParamKind::Float {
        min: 0.001,
        max: 10.0,
    },
    "s",
)
.default("0.05")
.doc("longest a write may block on a full output buffer");
const REOPEN: ParamSpec = ParamSpec::new(
    "reopen",
    ParamKind::Float {
        min: 0.0,
        max: 3600.0,
    },
    "s",
)
.default("0.5")
.doc("after a hang-up, open the same path again at this interval (0: stay down)");
const REQUIRE_EXACT: ParamSpec = ParamSpec::new("require_exact", ParamKind::Bool, "1")
    .default("true")
    .doc("refuse a device that does not keep a setting (false only for pseudo-terminals, which drop parity)");

/// `serial_link`: any serial framing.
pub const SERIAL_SPEC: DriverSpec = DriverSpec {
    kind: "serial_link",
    doc: "Serial port (UART, USB CDC-ACM, USB-serial), bytes both ways: `rx` publishes what \
          arrives in chunks of at most 64 bytes, at most one per period; `tx` samples are \
          written whole. Exclusive open, any baud rate, settings read back; silence or a \
          hang-up is a link loss (nothing published: stale input downstream), the path is \
          reopened. The mixer link (link_encode / link_decode) and MAVLink over a UART use it.",
    inputs: &[TX.spec()],
    outputs: &[RX.spec(), HEALTH.spec()],
    params: &[
        PATH,
        ParamSpec::new(
            "baud",
            ParamKind::Int {
                min: 1,
                max: 20_000_000,
            },
            "bit/s",
        )
        .default("921600")
        .doc("any integer (termios2 BOTHER); USB CDC-ACM ignores it"),
        ParamSpec::new(
            "parity",
            ParamKind::Str {
                choices: &["none", "even", "odd"],
            },
            "1",
        )
        .default("\"none\""),
        ParamSpec::new("stop_bits", ParamKind::Int { min: 1, max: 2 }, "1").default("1"),
        SILENCE_TIMEOUT.default("0.1"),
        READ_TIMEOUT,
        WRITE_TIMEOUT,
        REOPEN,
        REQUIRE_EXACT,
    ],
    rates: RateSpec::Range { min: 1, max: 2000 },
    default_rate: 200,
    streams: &["rx"],
    check: |p, _| serial_config(p, false).map(drop),
    open: |p, _| open(p, false),
    probe: |p, _, wait| probe(p, false, wait),
};

/// `sbus_uart`: 100 000 baud 8E2.
pub const SBUS_SPEC: DriverSpec = DriverSpec {
    kind: "sbus_uart",
    doc: "SBUS on a UART: 100 000 baud, 8 data bits, even parity, 2 stop bits (the inversion \
          is hardware: a transistor on a Pi or Jetson, built into Teensy and STM32F7/H7 \
          UARTs); bytes failing parity are dropped, not zeroed. `rx` from a receiver \
          (sbus_decode), `tx` to a flight controller (sbus_encode). Otherwise as serial_link.",
    inputs: &[TX.spec()],
    outputs: &[RX.spec(), HEALTH.spec()],
    params: &[
        PATH,
        SILENCE_TIMEOUT.default("0.05"),
        READ_TIMEOUT,
        WRITE_TIMEOUT,
        REOPEN,
        REQUIRE_EXACT,
    ],
    rates: RateSpec::Range { min: 1, max: 2000 },
    default_rate: 200,
    streams: &["rx"],
    check: |p, _| serial_config(p, true).map(drop),
    open: |p, _| open(p, true),
    probe: |p, _, wait| probe(p, true, wait),
};

/// The device layer's configuration of a node's parameters (validated, nothing opened).
pub fn serial_config(p: &Params, sbus: bool) -> Result<SerialConfig, ParamError> {
    let path = p.string("path")?;
    let mut c = if sbus {
        SerialConfig::sbus(path)
    } else {
        let mut c = SerialConfig::new(path, p.u32("baud")?);
        c.parity = match p.string("parity")?.as_str() {
            "even" => Parity::Even,
            "odd" => Parity::Odd,
            _ => Parity::None,
        };
        c.stop_bits = if p.i64("stop_bits")? == 2 {
            StopBits::Two
        } else {
            StopBits::One
        };
        c.data_bits = DataBits::Eight;
        c
    };
    c.silence_timeout = seconds(p, "silence_timeout")?;
    c.read_timeout = seconds(p, "read_timeout")?;
    c.write_timeout = seconds(p, "write_timeout")?;
    let reopen = p.f64("reopen")?;
    c.reopen = if reopen > 0.0 {
        ReopenPolicy::Every(seconds(p, "reopen")?)
    } else {
        ReopenPolicy::Never
    };
    c.require_exact = p.bool("require_exact")?;
    c.validate().map_err(param_error)?;
    Ok(c)
}

fn open(p: &Params, sbus: bool) -> Result<Box<dyn Driver>, DeviceError> {
    let cfg = serial_config(p, sbus).map_err(|e| DeviceError::new("?", e.to_string()))?;
    let link = SerialLink::open(cfg).map_err(device_error)?;
    Ok(Box::new(SerialNode { link }))
}

/// An open serial port as a driver node.
pub struct SerialNode {
    link: SerialLink,
}

impl SerialNode {
    pub fn new(link: SerialLink) -> Self {
        Self { link }
    }
}

impl Driver for SerialNode {
    fn run(self: Box<Self>, io: DriverIo) {
        let (reader, writer) = self.link.split();
        let DriverIo { out, input } = io;
        std::thread::scope(|s| {
            if input.is_wired(TX) {
                // should the thread not start, the far end sees silence and takes its
                // safe path (tx_dropped stays 0: nothing was offered)
                let _ = std::thread::Builder::new()
                    .name("drv-serial-tx".into())
                    .spawn_scoped(s, move || write_loop(writer, input));
            }
            read_loop(reader, out);
        });
    }
}

fn read_loop(mut reader: SerialReader, mut out: DriverOut) {
    let mut backlog: VecDeque<u8> = VecDeque::with_capacity(BACKLOG);
    let mut overflow = 0u64;
    while out.running() {
        let wait = if backlog.is_empty() {
            reader.config().read_timeout
        } else {
            out.window_wait(RX)
        };
        if let ReadEvent::Data(c) = reader.read_within(wait)
            && out.accepting()
        {
            for &b in c.bytes() {
                if backlog.len() < BACKLOG {
                    backlog.push_back(b);
                } else {
                    overflow += 1;
                }
            }
        }
        if !backlog.is_empty() && out.window_open(RX) {
            let n = backlog.len().min(crate::serial::CHUNK);
            let mut f = SerialFrame {
                len: n as u16,
                ..SerialFrame::default()
            };
            for (d, b) in f.data.0.iter_mut().zip(backlog.drain(..n)) {
                *d = b;
            }
            if out.publish(RX, f).is_none() && !out.accepting() {
                // the run is over: what is left is not the run's
                backlog.clear();
            }
        }
        count(&mut out, &reader.stats(), overflow);
    }
}

fn count(out: &mut DriverOut, s: &SerialStats, overflow: u64) {
    out.count_to(LINK_LOST.index(), s.link.link_lost);
    out.count_to(REOPENS.index(), s.link.reopens);
    out.count_to(RX_OVERFLOW.index(), overflow);
    out.count_to(UART_ERRORS.index(), s.uart.frame + s.uart.parity);
    out.count_to(UART_OVERRUNS.index(), s.uart.overrun + s.uart.buf_overrun);
    out.count_to(TX_DROPPED.index(), s.writes_dropped);
    out.count_to(TX_TIMEOUTS.index(), s.write_timeouts);
    out.count_to(REOPEN_FAILURES.index(), s.link.reopen_failures);
    out.flush_health();
}

fn write_loop(mut writer: SerialWriter, mut input: DriverIn) {
    while input.wait() {
        if let Some((f, _)) = input.take(TX)
            && !f.bytes().is_empty()
        {
            // failures are counted by the writer (tx_dropped, tx_timeouts)
            let _ = writer.write(f.bytes());
        }
    }
}

/// `dart devices`: open (exclusive, settings read back), then listen for `wait`.
fn probe(p: &Params, sbus: bool, wait: Duration) -> Vec<Probe> {
    let cfg = match serial_config(p, sbus) {
        Ok(c) => c,
        Err(e) => return vec![Probe::new("?", ProbeStatus::Failed, e.to_string())],
    };
    let path = cfg.path.clone();
    let link = match SerialLink::open(SerialConfig {
        reopen: ReopenPolicy::Never,
        ..cfg
    }) {
        Ok(l) => l,
        Err(e) => return vec![probe_error(&e)],
    };
    let applied = link.applied();
    let settings = format!(
        "{} baud {:?} {:?} {:?}{}",
        applied.baud,
        applied.data_bits,
        applied.parity,
        applied.stop_bits,
        if link.mismatches().is_empty() {
            String::new()
        } else {
            format!(" (not kept: {})", link.mismatches().join("; "))
        }
    );
    let (mut reader, _writer) = link.split();
    let t0 = Instant::now();
    let mut got = Vec::new();
    while t0.elapsed() < wait && got.len() < 4096 {
        match reader.read() {
            ReadEvent::Data(c) => got.extend_from_slice(c.bytes()),
            ReadEvent::LinkLost(crate::serial::LostCause::HangUp(why)) => {
                return vec![Probe::new(path, ProbeStatus::Failed, why)];
            }
            _ => {}
        }
    }
    if got.is_empty() {
        return vec![Probe::new(
            path,
            ProbeStatus::Silent,
            format!(
                "opened ({settings}); no byte within {:.1} s (is the far end powered and sending?)",
                wait.as_secs_f64()
            ),
        )];
    }
    vec![Probe::new(
        path,
        ProbeStatus::Ok,
        format!(
            "{} bytes in {:.1} s ({settings}): {}",
            got.len(),
            t0.elapsed().as_secs_f64(),
            hex(&got, 12)
        ),
    )]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(spec: &DriverSpec, given: &[(&str, &str)]) -> Params {
        Params::resolve(spec.params, given).unwrap()
    }

    #[test]
    fn parameters_become_the_device_configuration() {
        let p = params(
            &SERIAL_SPEC,
            &[
                ("path", "\"/dev/ttyACM0\""),
                ("baud", "115200"),
                ("parity", "\"even\""),
                ("stop_bits", "2"),
                ("reopen", "0.0"),
            ],
        );
        let c = serial_config(&p, false).unwrap();
        assert_eq!(
            (c.baud, c.parity, c.stop_bits),
            (115_200, Parity::Even, StopBits::Two)
        );
        assert_eq!(c.reopen, ReopenPolicy::Never);
        assert_eq!(c.silence_timeout, Duration::from_millis(100));
        let p = params(&SBUS_SPEC, &[("path", "\"/dev/ttyAMA1\"")]);
        let c = serial_config(&p, true).unwrap();
        assert_eq!(
            (c.baud, c.parity, c.stop_bits, c.silence_timeout),
            (
                100_000,
                Parity::Even,
                StopBits::Two,
                Duration::from_millis(50)
            )
        );
        assert_eq!(c.reopen, ReopenPolicy::Every(Duration::from_millis(500)));
        // the device layer's own rule, reported at the parameter
        let p = params(
            &SERIAL_SPEC,
            &[
                ("path", "\"/dev/x\""),
                ("silence_timeout", "0.002"),
                ("read_timeout", "0.01"),
            ],
        );
        let e = serial_config(&p, false).unwrap_err();
        assert_eq!(e.param, "silence_timeout");
    }
}
