//! The one error type of the device layer: every error names the device (path, address
//! or bus) and what failed, so that a message like
//! `/dev/ttyAMA0: permission denied (add the user to the `dialout` group)` reaches the
//! user unchanged. Nothing in `drivers/` panics on device input; what a device sends is
//! counted (see [`crate::stats`]), what the system refuses is a [`DriverError`].

use std::fmt;

/// What failed, without the device name (see [`DriverError`]).
#[derive(Debug, thiserror::Error)]
pub enum ErrorKind {
    /// The device does not exist (unplugged, wrong path, kernel driver not loaded).
    #[error("no such device (is it plugged in, is the path right?)")]
    Missing,
    /// The process may not open the device.
    #[error("permission denied (add the user to the `dialout` group, or check the udev rule)")]
    PermissionDenied,
    /// Another process holds the device (exclusive open: TIOCEXCL + flock), or the
    /// address is in use.
    #[error("busy: another process has it open ({0})")]
    Busy(String),
    /// A parameter is not valid for this device kind (before anything was opened).
    #[error("invalid parameter `{param}`: {detail}")]
    InvalidParam { param: &'static str, detail: String },
    /// The device refused or silently changed a setting.
    #[error("cannot configure {setting}: {detail}")]
    Config {
        setting: &'static str,
        detail: String,
    },
    /// The link is down (hang-up / EIO / unplugged, or no bytes for longer than the
    /// silence timeout) and no reopen succeeded.
    #[error("link lost: {0}")]
    LinkLost(String),
    /// A write could not complete within its timeout.
    #[error("write timed out after {0} ms")]
    WriteTimeout(u64),
    /// Any other operating-system error, with the operation that failed.
    #[error("{op}: {source}")]
    Io {
        op: &'static str,
        #[source]
        source: std::io::Error,
    },
}

/// An error of one device: `DEVICE: what failed`.
#[derive(Debug)]
pub struct DriverError {
    /// Device path, network address or bus name, as the user wrote it.
    pub device: String,
    pub kind: ErrorKind,
}

impl DriverError {
    pub fn new(device: impl Into<String>, kind: ErrorKind) -> Self {
        Self {
            device: device.into(),
            kind,
        }
    }

    /// Maps an OS error of operation `op` on `device` to the kinds a user can act on
    /// (missing, permission, busy); anything else stays [`ErrorKind::Io`].
    pub fn from_io(device: impl Into<String>, op: &'static str, e: std::io::Error) -> Self {
        use std::io::ErrorKind as K;
        let kind = match (e.raw_os_error(), e.kind()) {
            (Some(libc::ENOENT) | Some(libc::ENODEV) | Some(libc::ENXIO), _) | (_, K::NotFound) => {
                ErrorKind::Missing
            }
            (Some(libc::EACCES) | Some(libc::EPERM), _) | (_, K::PermissionDenied) => {
                ErrorKind::PermissionDenied
            }
            (Some(libc::EBUSY) | Some(libc::EWOULDBLOCK), _) | (_, K::AddrInUse) => {
                ErrorKind::Busy(e.to_string())
            }
            _ => ErrorKind::Io { op, source: e },
        };
        Self::new(device, kind)
    }

    pub fn invalid(
        device: impl Into<String>,
        param: &'static str,
        detail: impl fmt::Display,
    ) -> Self {
        Self::new(
            device,
            ErrorKind::InvalidParam {
                param,
                detail: detail.to_string(),
            },
        )
    }
}

impl fmt::Display for DriverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.device, self.kind)
    }
}

impl std::error::Error for DriverError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        std::error::Error::source(&self.kind)
    }
}

pub type Result<T, E = DriverError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn os_errors_map_to_actionable_kinds() {
        let e = |code| {
            DriverError::from_io("/dev/ttyX", "open", std::io::Error::from_raw_os_error(code))
        };
        assert!(matches!(e(libc::ENOENT).kind, ErrorKind::Missing));
        assert!(matches!(e(libc::ENXIO).kind, ErrorKind::Missing));
        assert!(matches!(e(libc::EACCES).kind, ErrorKind::PermissionDenied));
        assert!(matches!(e(libc::EBUSY).kind, ErrorKind::Busy(_)));
        assert!(matches!(
            e(libc::EINVAL).kind,
            ErrorKind::Io { op: "open", .. }
        ));
        let msg = e(libc::EACCES).to_string();
        assert!(msg.starts_with("/dev/ttyX: permission denied"), "{msg}");
    }
}
