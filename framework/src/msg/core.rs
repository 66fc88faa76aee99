//! The messages shared by the thesis's blocks, the simulator and the drivers.
//! Frames are those of [`super::frames`]; units SI unless the field says otherwise.

use super::Bytes;
use super::Message;
use nalgebra::{UnitQuaternion, Vector3};

/// One IMU sample in the body frame (FRD).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "ImuSample")]
pub struct ImuSample {
    /// Angular rate of the body, rad/s, body frame.
    pub gyro: Vector3<f64>,
    /// Specific force (what an accelerometer reads: −g when at rest, i.e. (0, 0, −9.81)
    /// in FRD for a level body), m/s², body frame.
    pub accel: Vector3<f64>,
}

/// An attitude estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "Attitude")]
pub struct Attitude {
    /// q_ned_body: rotates body vectors into NED (4.11), scalar first in CSV (`q.w`).
    pub q: UnitQuaternion<f64>,
}

/// Pose of one fiducial marker (or gate tag) seen by the camera (4.1, 4.5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MarkerPose")]
pub struct MarkerPose {
    pub id: u32,
    /// Q^c: the marker centre in the camera frame, m.
    pub p_marker_cam: Vector3<f64>,
    /// Φ as a rotation: marker axes expressed in the camera frame (q_cam_marker).
    pub q_cam_marker: UnitQuaternion<f64>,
}

/// Maximum markers reported from one frame.
pub const MAX_MARKERS: usize = 8;

/// All markers found in one camera frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MarkerDetections")]
pub struct MarkerDetections {
    /// Tick at which the frame was captured (vision latency = publication − capture).
    pub capture_tick: u64,
    /// Number of valid entries in `markers`.
    pub count: u32,
    pub markers: [MarkerPose; MAX_MARKERS],
}

impl MarkerDetections {
    pub fn iter(&self) -> impl Iterator<Item = &MarkerPose> {
        self.markers.iter().take(self.count as usize)
    }

    pub fn find(&self, id: u32) -> Option<&MarkerPose> {
        self.iter().find(|m| m.id == id)
    }

    /// Adds a marker; false (and nothing added) when already full.
    pub fn push(&mut self, m: MarkerPose) -> bool {
        match self.markers.get_mut(self.count as usize) {
            Some(slot) => {
                *slot = m;
                self.count += 1;
                true
            }
            None => false,
        }
    }
}

/// Pose of the body (centre of thrust) in the fixed frame: the output of every
/// position estimator and of the T265.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "Pose")]
pub struct Pose {
    /// Q̂^f: position of the centre of thrust in the fixed frame, m.
    pub p_fixed: Vector3<f64>,
    /// Velocity in the fixed frame, m/s (zero where the estimator has none).
    pub v_fixed: Vector3<f64>,
    /// Attitude of the body in the fixed frame (q_fixed_body).
    pub q_fixed_body: UnitQuaternion<f64>,
    /// Heading ψ_b^f about +y_fixed, rad (see `frames`).
    pub psi: f64,
    /// False until the estimator has a fix, or while it holds after losing it.
    pub valid: bool,
}

/// A trajectory set-point in the fixed frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "Setpoint")]
pub struct Setpoint {
    /// Desired position Q̄ of the centre of thrust, m, fixed frame.
    pub p_fixed: Vector3<f64>,
    /// Feed-forward velocity, m/s, fixed frame.
    pub v_fixed: Vector3<f64>,
    /// Desired heading ψ_d^f, rad.
    pub psi: f64,
}

/// The cyber-pilot's command to the angle-mode flight controller (Fig. 4.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "AttitudeCommand")]
pub struct AttitudeCommand {
    /// Roll reference, rad (positive: right side down).
    pub roll: f64,
    /// Pitch reference, rad (positive: nose up).
    pub pitch: f64,
    /// Yaw-rate reference about body z (down), rad/s.
    pub yaw_rate: f64,
    /// Collective thrust, normalised 0..1 of the throttle range.
    pub thrust: f64,
}

/// RC channel pulse widths in µs (1000..2000 nominal), as the receiver or mixer sees them.
#[derive(Clone, Copy, Debug, PartialEq, Message)]
#[repr(C)]
#[message(name = "RcChannels")]
pub struct RcChannels {
    pub us: [u16; 16],
    /// Number of meaningful channels (8 for PPM, 16 for SBUS).
    pub count: u8,
    /// The link reported failsafe / signal loss.
    pub failsafe: bool,
}

impl Default for RcChannels {
    fn default() -> Self {
        Self {
            us: [1500; 16],
            count: 8,
            failsafe: false,
        }
    }
}

/// Raw bytes of one link frame (PPM timings, SBUS frame, mixer-link frame).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "SerialFrame")]
pub struct SerialFrame {
    pub len: u16,
    pub data: Bytes<64>,
}

impl SerialFrame {
    pub fn bytes(&self) -> &[u8] {
        &self.data.0[..usize::from(self.len).min(64)]
    }

    /// Builds a frame; bytes beyond 64 are dropped (returns None then).
    pub fn from_bytes(b: &[u8]) -> Option<Self> {
        let mut f = Self::default();
        let n = b.len();
        if n > 64 {
            return None;
        }
        f.data.0[..n].copy_from_slice(b);
        f.len = n as u16;
        Some(f)
    }
}

/// Flight modes selected by the pilot's RC switches (3.2.4, 4.4.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "FlightMode")]
pub struct FlightMode {
    /// Autonomous flight enabled (the cyber-pilot's set-points are mixed in).
    pub autonomous: bool,
    /// Mission enabled (the supervisor walks its gates / trajectory); else hover.
    pub mission: bool,
}

/// Mission progress reported by a supervisor or trajectory block.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "MissionStatus")]
pub struct MissionStatus {
    /// Index into the desired gate sequence of the gate being approached.
    pub target_index: u32,
    /// Id of that gate (u32::MAX when none).
    pub target_id: u32,
    /// Number of gates crossed so far.
    pub crossed: u32,
    /// Hovering because the next gate is not yet in the map.
    pub waiting: bool,
    pub complete: bool,
}

/// A scalar, for small test graphs and tools.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "Scalar")]
pub struct Scalar {
    pub value: f64,
}

/// Grey image width and height of the thesis's vision pipeline (4.4.2).
pub const FRAME_SIZE: usize = 660;

/// One 660x660 8-bit grey camera frame. 435 kB: executors hand readers a reference
/// to the published slot, never a copy.
#[derive(Clone, Copy, Message)]
#[repr(C)]
#[message(name = "GrayFrame")]
pub struct GrayFrame {
    pub capture_tick: u64,
    pub width: u32,
    pub height: u32,
    /// Row-major pixels, `width * height` of them used.
    pub pixels: Bytes<{ FRAME_SIZE * FRAME_SIZE }>,
}

impl Default for GrayFrame {
    fn default() -> Self {
        Self {
            capture_tick: 0,
            width: FRAME_SIZE as u32,
            height: FRAME_SIZE as u32,
            pixels: Bytes([0; FRAME_SIZE * FRAME_SIZE]),
        }
    }
}

impl std::fmt::Debug for GrayFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "GrayFrame({}x{} @{})",
            self.width, self.height, self.capture_tick
        )
    }
}
