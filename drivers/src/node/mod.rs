//! The driver kinds a graph file can declare (`drivers:`, see
//! `dart_framework::driver` and docs/drivers.md): each binds a device of this crate to
//! typed ports, publishes what the device sends through the real-time executor's
//! source handle (stamped at arrival), drains its input wires to the device, and counts
//! what goes wrong on its standard `health` output, so that the counters are recorded
//! and replayed like any wire.
//!
//! | kind | device | outputs | inputs |
//! |---|---|---|---|
//! | `serial_link` | a UART / USB serial port (mixer link) | `rx` bytes | `tx` bytes |
//! | `sbus_uart` | a UART at 100 000 8E2 (SBUS receiver, flight controller) | `rx` bytes | `tx` bytes |
//! | `camera` | V4L2, GStreamer pipeline or video file | `frame` | |
//! | `mavlink_pose` | MAVLink ODOMETRY / VISION_POSITION_ESTIMATE over UDP or serial | `pose` | |
//! | `mavlink_autopilot` | PX4 / ArduPilot over MAVLink | `status` | `command` |
//! | `altimu` | AltIMU-10 v5/v6 on I2C (LSM6DS33 / LSM6DSO) | `imu` | |

pub mod autopilot;
pub mod camera;
pub mod imu;
pub mod pose;
pub mod serial_link;

use crate::error::{DriverError, ErrorKind};
use dart_framework::DriverSpec;
use dart_framework::driver::{DeviceError, Probe, ProbeStatus};
use dart_framework::param::{ParamError, Params};
use std::time::Duration;

/// Every driver kind of this crate (`Registry::with_drivers(&[&dart_drivers::all()])`).
pub fn all() -> Vec<DriverSpec> {
    vec![
        autopilot::SPEC,
        camera::SPEC,
        imu::SPEC,
        pose::SPEC,
        serial_link::SERIAL_SPEC,
        serial_link::SBUS_SPEC,
    ]
}

/// A device-layer error as the start reports it (`DEVICE: what failed`).
pub(crate) fn device_error(e: DriverError) -> DeviceError {
    DeviceError::new(e.device, e.kind.to_string())
}

/// A device-layer error as a probe result.
pub(crate) fn probe_error(e: &DriverError) -> Probe {
    let status = match e.kind {
        ErrorKind::Missing => ProbeStatus::Missing,
        ErrorKind::PermissionDenied => ProbeStatus::Denied,
        ErrorKind::Busy(_) => ProbeStatus::Busy,
        _ => ProbeStatus::Failed,
    };
    Probe::new(&e.device, status, e.kind.to_string())
}

/// A parameter in seconds as a duration (its schema bounds it).
pub(crate) fn seconds(p: &Params, name: &str) -> Result<Duration, ParamError> {
    let s = p.f64(name)?;
    Duration::try_from_secs_f64(s).map_err(|e| ParamError::new(name, e.to_string()))
}

/// A device-layer error found while reading parameters (before anything was opened),
/// as the parameter error the graph checker locates.
pub(crate) fn param_error(e: DriverError) -> ParamError {
    match e.kind {
        ErrorKind::InvalidParam { param, detail } => ParamError::new(param, detail),
        other => ParamError::new("?", other.to_string()),
    }
}

/// First bytes of a buffer in hex, for probe reports.
pub(crate) fn hex(b: &[u8], n: usize) -> String {
    let s: Vec<String> = b.iter().take(n).map(|x| format!("{x:02x}")).collect();
    let more = if b.len() > n { " ..." } else { "" };
    format!("{}{more}", s.join(" "))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_driver_kinds_make_a_registry() {
        let r = dart_framework::Registry::build(&[])
            .and_then(|r| r.with_drivers(&[&super::all()]))
            .unwrap();
        assert_eq!(r.drivers().count(), super::all().len());
    }
}
