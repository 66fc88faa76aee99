//! `altimu`: the gyroscope and accelerometer of a Pololu AltIMU-10 v5 (LSM6DS33) or v6
//! (LSM6DSO) on a Linux I2C bus as a driver node publishing [`ImuSample`]s in the body
//! frame FRD, SI units (DART-1, 4.4.1).
//!
//! User-space I2C has no data-ready interrupt: the node polls STATUS_REG every
//! `poll_interval` and publishes a sample as soon as both sensors flag new data,
//! stamped with the tick of the read (the sample was taken at most one output-data
//! period earlier), at most one per period of the node: with the output data rate above
//! the node's rate (208 Hz into 200 Hz) a sample arriving early waits for the next
//! window and is replaced by a newer one, counted in `dropped`. A failed transfer drops that sample and is counted (`bus_errors`);
//! no new sample for ten output-data periods is a stall (counted once per episode):
//! downstream blocks see a stale input. The magnetometer (LIS3MDL) and barometer
//! (LPS25H / LPS22DF) of the board are probed by `dart devices` but not published
//! (the thesis's fusion uses gyroscope and accelerometer only).

use crate::clock::monotonic_ns;
use crate::i2c::{I2cDeviceError, open_bus};
use crate::lsm6::{AccelRange, GyroRange, Lsm6, Lsm6Config, Odr};
use crate::mounting::Mounting;
use dart_framework::block::Counter;
use dart_framework::driver::{
    DeviceError, Driver, DriverContext, DriverIo, DriverOut, Probe, ProbeStatus,
};
use dart_framework::msg::{Health, ImuSample};
use dart_framework::param::ParamError;
use dart_framework::{DriverSpec, Out, ParamKind, ParamSpec, Params, RateSpec};
use embedded_hal::i2c::I2c;
use std::time::Duration;

const IMU: Out<ImuSample> = Out::new(0, "imu", "gyroscope and accelerometer, body frame FRD, SI");
const BUS_ERRORS: Counter = Counter::new(
    0,
    "bus_errors",
    "I2C transfers that failed (not acknowledged, bus error): that sample is dropped",
);
const STALLS: Counter = Counter::new(
    1,
    "stalls",
    "episodes of no new sample for ten output-data periods",
);
const DROPPED: Counter = Counter::new(
    2,
    "dropped",
    "samples replaced by a newer one before publication (the chip's rate above the node's)",
);
const HEALTH: Out<Health> = Out::health(1, &[BUS_ERRORS.spec(), STALLS.spec(), DROPPED.spec()]);

const ODRS: &[&str] = &["12.5", "26", "52", "104", "208", "416", "833", "1666"];

pub const SPEC: DriverSpec = DriverSpec {
    kind: "altimu",
    doc: "AltIMU-10 v5 (LSM6DS33) or v6 (LSM6DSO) on a Linux I2C bus: identity checked \
          (WHO_AM_I), configured and read back; STATUS_REG polled, each new gyroscope + \
          accelerometer sample converted to SI with the datasheet sensitivities and rotated \
          into the body frame FRD by `mounting`; bus errors and stalls counted.",
    inputs: &[],
    outputs: &[IMU.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("bus", ParamKind::Str { choices: &[] }, "1")
            .default("\"/dev/i2c-1\"")
            .doc("the I2C bus (a Raspberry Pi's GPIO header: /dev/i2c-1)"),
        ParamSpec::new("address", ParamKind::Int { min: 0x08, max: 0x77 }, "1")
            .default("107")
            .doc("7-bit address of the LSM6: 107 (0x6B, SA0 high, the AltIMU) or 106 (0x6A)"),
        ParamSpec::new("odr", ParamKind::Str { choices: ODRS }, "Hz")
            .default("\"208\"")
            .doc("output data rate of both sensors"),
        ParamSpec::new(
            "gyro_range",
            ParamKind::Str {
                choices: &["250", "500", "1000", "2000"],
            },
            "deg/s",
        )
        .default("\"2000\""),
        ParamSpec::new(
            "accel_range",
            ParamKind::Str {
                choices: &["2", "4", "8", "16"],
            },
            "g",
        )
        .default("\"16\""),
        ParamSpec::new("mounting", ParamKind::Str { choices: &[] }, "1")
            .default("\"x,-y,-z\"")
            .doc("the chip axis along body x, y, z (board flat, components up, x arrow forward: x,-y,-z)"),
        ParamSpec::new(
            "poll_interval",
            ParamKind::Float {
                min: 0.0002,
                max: 0.1,
            },
            "s",
        )
        .default("0.001")
        .doc("how often STATUS_REG is read (well below the output data period)"),
    ],
    rates: RateSpec::Range { min: 1, max: 2000 },
    default_rate: 200,
    streams: &[],
    check: |p, _| imu_config(p).map(drop),
    open,
    probe,
};

/// The node's parameters: bus path, chip configuration, poll interval.
pub struct ImuParams {
    pub bus: String,
    pub config: Lsm6Config,
    pub poll: Duration,
}

/// The device layer's configuration of a node's parameters (nothing opened).
pub fn imu_config(p: &Params) -> Result<ImuParams, ParamError> {
    let odr = match p.string("odr")?.as_str() {
        "12.5" => Odr::Hz12_5,
        "26" => Odr::Hz26,
        "52" => Odr::Hz52,
        "104" => Odr::Hz104,
        "416" => Odr::Hz416,
        "833" => Odr::Hz833,
        "1666" => Odr::Hz1666,
        _ => Odr::Hz208,
    };
    let gyro_range = match p.string("gyro_range")?.as_str() {
        "250" => GyroRange::Dps250,
        "500" => GyroRange::Dps500,
        "1000" => GyroRange::Dps1000,
        _ => GyroRange::Dps2000,
    };
    let accel_range = match p.string("accel_range")?.as_str() {
        "2" => AccelRange::G2,
        "4" => AccelRange::G4,
        "8" => AccelRange::G8,
        _ => AccelRange::G16,
    };
    let mounting = Mounting::parse(&p.string("mounting")?)
        .map_err(|e| ParamError::new("mounting", e.to_string()))?;
    let poll = Duration::from_secs_f64(p.f64("poll_interval")?);
    if poll.as_secs_f64() * odr.hz() > 0.5 {
        return Err(ParamError::new(
            "poll_interval",
            format!(
                "{} s is not well below the output data period at {} Hz (at most half of it)",
                poll.as_secs_f64(),
                odr.hz()
            ),
        ));
    }
    Ok(ImuParams {
        bus: p.string("bus")?,
        config: Lsm6Config {
            address: p.i64("address")? as u8,
            odr,
            gyro_range,
            accel_range,
            mounting,
        },
        poll,
    })
}

fn open(p: &Params, _: &DriverContext) -> Result<Box<dyn Driver>, DeviceError> {
    let cfg = imu_config(p).map_err(|e| DeviceError::new("I2C", e.to_string()))?;
    let bus = open_bus(&cfg.bus).map_err(|e| DeviceError::new(&cfg.bus, e.to_string()))?;
    let imu = Lsm6::new(bus, cfg.config).map_err(|e| DeviceError::new(&cfg.bus, e.to_string()))?;
    Ok(Box::new(ImuNode::new(imu, cfg.poll)))
}

/// An identified and configured LSM6 on any embedded-hal bus as a driver node (the
/// Linux bus in flight; a transaction script in tests).
pub struct ImuNode<I> {
    imu: Lsm6<I>,
    poll: Duration,
}

impl<I: I2c + Send> ImuNode<I> {
    pub fn new(imu: Lsm6<I>, poll: Duration) -> Self {
        Self { imu, poll }
    }
}

impl<I: I2c + Send> Driver for ImuNode<I> {
    fn run(mut self: Box<Self>, io: DriverIo) {
        let DriverIo { mut out, .. } = io;
        let stall_ns = (10.0 / self.imu.config().odr.hz() * 1e9) as u64;
        let last = monotonic_ns();
        let (mut stalls, mut stalled) = (0u64, false);
        // samples read before tick 0 would be refused: leave the chip alone until then
        while out.running() && !out.accepting() {
            std::thread::sleep(self.poll);
        }
        let mut last = monotonic_ns().max(last);
        let (mut pending, mut dropped) = (None, 0u64);
        while out.running() {
            if let Ok(Some(r)) = self.imu.poll() {
                last = r.capture_ns;
                stalled = false;
                if pending.replace(r.sample).is_some() {
                    dropped += 1;
                }
            }
            // at most one sample per period of the node: a faster chip's extra samples
            // are replaced by the newest, not queued
            if pending.is_some()
                && out.window_open(IMU)
                && let Some(s) = pending.take()
            {
                out.publish(IMU, s);
            }
            if !stalled && monotonic_ns().saturating_sub(last) > stall_ns {
                stalled = true;
                stalls += 1;
            }
            count(&mut out, self.imu.counters().bus_errors, stalls, dropped);
            std::thread::sleep(self.poll);
        }
    }
}

fn count(out: &mut DriverOut, bus_errors: u64, stalls: u64, dropped: u64) {
    out.count_to(BUS_ERRORS.index(), bus_errors);
    out.count_to(STALLS.index(), stalls);
    out.count_to(DROPPED.index(), dropped);
    out.flush_health();
}

/// One chip's WHO_AM_I on a bus.
fn who_am_i<I: I2c>(bus: &mut I, address: u8) -> Result<u8, I::Error> {
    let mut v = [0u8];
    bus.write_read(address, &[0x0F], &mut v)?;
    Ok(v[0])
}

/// `dart devices`: the identity registers of the three chips of the board.
fn probe(p: &Params, _: &DriverContext, _: Duration) -> Vec<Probe> {
    let cfg = match imu_config(p) {
        Ok(c) => c,
        Err(e) => return vec![Probe::new("I2C", ProbeStatus::Failed, e.to_string())],
    };
    let mut bus = match open_bus(&cfg.bus) {
        Ok(b) => b,
        Err(e) => {
            let text = e.to_string();
            let status = if text.contains("no such bus") {
                ProbeStatus::Missing
            } else if text.contains("ermission") {
                ProbeStatus::Denied
            } else {
                ProbeStatus::Failed
            };
            return vec![Probe::new(cfg.bus, status, text)];
        }
    };
    // (chip, address, the WHO_AM_I values it may answer with their names)
    type Chip<'a> = (&'a str, u8, &'a [(u8, &'a str)]);
    let chips: [Chip; 3] = [
        (
            "LSM6",
            cfg.config.address,
            &[(0x69, "LSM6DS33 (AltIMU-10 v5)"), (0x6C, "LSM6DSO (v6)")],
        ),
        (
            "LIS3MDL",
            crate::lis3mdl::ADDRESS_SA1_HIGH,
            &[(crate::lis3mdl::WHO_AM_I_VALUE, "LIS3MDL")],
        ),
        (
            "LPS",
            crate::lps::ADDRESS_SA0_HIGH,
            &[(0xBD, "LPS25H (v5)"), (0xB4, "LPS22DF (v6)")],
        ),
    ];
    chips
        .iter()
        .map(|(chip, addr, known)| {
            let device = format!("{} @ {addr:#04x}", cfg.bus);
            match who_am_i(&mut bus, *addr) {
                Ok(v) => match known.iter().find(|(id, _)| *id == v) {
                    Some((_, name)) => Probe::new(
                        device,
                        ProbeStatus::Ok,
                        format!("WHO_AM_I {v:#04x}: {name}"),
                    ),
                    None => Probe::new(
                        device,
                        ProbeStatus::Wrong,
                        format!("{chip}: WHO_AM_I reads {v:#04x}, not a chip of the AltIMU-10"),
                    ),
                },
                Err(e) => {
                    let kind = embedded_hal::i2c::Error::kind(&e);
                    Probe::new(
                        device,
                        ProbeStatus::Missing,
                        format!(
                            "{chip}: no answer ({}): check wiring, power and pull-ups",
                            crate::i2c::kind_text(kind)
                        ),
                    )
                }
            }
        })
        .collect()
}

/// The node's driver on a bus of the caller's (a transaction script in a test), with
/// the node's parameters: identity checked and chip configured as on the Linux bus.
pub fn on_bus<I: I2c + Send + 'static>(
    bus: I,
    p: &Params,
) -> Result<Box<dyn Driver>, I2cDeviceError> {
    let cfg = imu_config(p).map_err(|e| I2cDeviceError::Open {
        path: "bus".into(),
        reason: e.to_string(),
    })?;
    Ok(Box::new(ImuNode::new(
        Lsm6::new(bus, cfg.config)?,
        cfg.poll,
    )))
}
