//! Pose input replacing the discontinued RealSense T265: MAVLink `ODOMETRY` (#331) and
//! `VISION_POSITION_ESTIMATE` (#102) from any visual-inertial odometry (VOXL, OpenVINS,
//! VINS-Fusion, Basalt, a motion-capture bridge) over UDP or a serial port, converted
//! into the project's fixed frame as a [`Pose`] stamped with its arrival time.
//!
//! **The one conversion** ([`FrameAlignment`]). Frames (see
//! `dart_framework::msg::frames`):
//! * `l`, the sender's local earth-fixed frame brought to NED-like axes: x horizontal
//!   along the sender's reference heading (North for `LOCAL_NED`, the initial forward
//!   direction for `LOCAL_FRD`, which VIOs use), y to the right of it, z down. ENU and
//!   FLU senders are first rotated into this ([`local_to_ned_like`]).
//! * `b`, the body: FRD (x forward, y right, z down). A FLU child frame is rotated into
//!   it ([`frd_to_child`]).
//! * `f`, the fixed frame: x right of a drone facing the marker, **y up**, **z from the
//!   marker towards the drone**.
//!
//! With `yaw0` the heading of `x_l` measured from the direction *towards the marker*
//! (−z_f), positive clockwise seen from above (the NED yaw sense), and `origin_fixed`
//! the position of the sender's origin in `f` (a VIO started on the ground 4 m in
//! front of the marker, camera 0.1 m high: `(0, 0.1, 4)`, `yaw0 = 0`):
//!
//! ```text
//! R_fl = R_fn · R_z(yaw0),   R_fn: N → −z_f, E → +x_f, D → −y_f   (frames::r_fixed_ned)
//! p_f  = R_fl · p_l + origin_fixed
//! v_f  = R_fl · v_l
//! q_fb = R_fl ⊗ q_lb,        ψ = frames::heading_fixed(q_fb)
//! ```
//!
//! MAVLink quaternions are `[w, x, y, z]` and rotate body vectors into the local frame
//! (`q_lb`). `ODOMETRY` velocities are in `child_frame_id`: in the body frame for
//! `BODY_FRD` (`v_l = q_lb · v_b`), or in a local frame when `child_frame_id` names one.
//! `VISION_POSITION_ESTIMATE` is local NED with Z-Y-X Euler angles and no velocity
//! (`v_fixed = 0`).
//!
//! **Validity** (`Pose.valid = false`, and the reason in [`PoseSample::invalid`]):
//! * tracking loss: `ODOMETRY.quality` below [`PoseConfig::min_quality`]. MAVLink:
//!   −1 failed, 0 unknown, 1 worst .. 100 best; the default minimum 0 accepts good and
//!   unknown (ArduPilot's `VISO_QUAL_MIN` has the same meaning; −1 accepts everything).
//!   `VISION_POSITION_ESTIMATE` carries no quality and is never rejected for it;
//! * an origin reset (the message's `reset_counter` changed: a VIO restart or a SLAM
//!   loop closure made the estimate jump): the changed sample and the next
//!   `reset_hold_samples − 1` are invalid, so that estimators downstream see the
//!   discontinuity instead of a jump. The first sample sets the baseline;
//! * NaN or infinite values, a quaternion whose norm is not within 10 % of 1, or a
//!   frame this module does not convert: the pose is all zeros and invalid.
//!
//! **Time**: `arrival_ns` is `CLOCK_MONOTONIC` at reception (the tick the executor
//! stamps); the sender's `time_usec` is kept and related to it by
//! [`crate::clock::SenderClock`] (offset at minimum delay, excess delay of this
//! sample). Without TIMESYNC the absolute delay is unknown; the VIO's own latency
//! (exposure to publication, 5-30 ms) comes on top.
//!
//! Pitfalls: VIOs send `LOCAL_FRD`/`BODY_FRD` when configured for ArduPilot
//! (`VISO_TYPE = 3`) and ENU/FLU in ROS setups; check with `frame_id` in the stats.
//! Duplicate or reordered frames are dropped by [`crate::mav_link`]. Set
//! [`PoseConfig::source_system`] when the link also carries an autopilot that may
//! forward odometry.

use crate::clock::SenderClock;
use crate::error::Result;
use crate::mav_link::{MavConfig, MavIn, MavLink, MavPoll, MavStats};
use dart_framework::msg::Pose;
use dart_framework::msg::frames::{heading_fixed, r_fixed_ned};
use mavlink::dialects::common::{
    MavFrame, MavMessage, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// A pose in the sender's NED-like local frame `l` (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalPose {
    /// Position, m, frame `l`.
    pub p_l: Vector3<f64>,
    /// Velocity, m/s, frame `l`.
    pub v_l: Vector3<f64>,
    /// Attitude: rotates body FRD vectors into `l`.
    pub q_lb: UnitQuaternion<f64>,
}

impl LocalPose {
    pub fn new(p_l: Vector3<f64>, v_l: Vector3<f64>, q_lb: UnitQuaternion<f64>) -> Self {
        Self { p_l, v_l, q_lb }
    }
}

/// Where the sender's local frame sits in the fixed frame (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameAlignment {
    /// Position of the sender's origin in the fixed frame, m.
    pub origin_fixed: Vector3<f64>,
    /// Heading of the sender's x axis from the direction towards the marker, rad,
    /// positive clockwise seen from above.
    pub yaw0: f64,
}

impl Default for FrameAlignment {
    fn default() -> Self {
        Self {
            origin_fixed: Vector3::zeros(),
            yaw0: 0.0,
        }
    }
}

impl FrameAlignment {
    /// R_fl = R_fn · R_z(yaw0).
    pub fn r_fixed_local(&self) -> Rotation3<f64> {
        r_fixed_ned() * Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw0)
    }

    /// The pose in the fixed frame of a local pose (`valid` true).
    pub fn to_fixed(&self, l: &LocalPose) -> Pose {
        let r = self.r_fixed_local();
        let q_fb = UnitQuaternion::from_rotation_matrix(&r) * l.q_lb;
        Pose {
            p_fixed: r * l.p_l + self.origin_fixed,
            v_fixed: r * l.v_l,
            q_fixed_body: q_fb,
            psi: heading_fixed(&q_fb),
            valid: true,
        }
    }

    /// The inverse of [`Self::to_fixed`] (for a test sender, or to send DART's own
    /// estimate to an autopilot).
    pub fn to_local(&self, pose: &Pose) -> LocalPose {
        let r_inv = self.r_fixed_local().inverse();
        LocalPose {
            p_l: r_inv * (pose.p_fixed - self.origin_fixed),
            v_l: r_inv * pose.v_fixed,
            q_lb: UnitQuaternion::from_rotation_matrix(&r_inv) * pose.q_fixed_body,
        }
    }
}

fn rot(m: Matrix3<f64>) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(m)
}

/// Rotation taking coordinates in a MAVLink local frame into the NED-like frame `l`:
/// identity for NED and FRD frames, ENU → NED (x_n = y_e, y_n = x_e, z_n = −z_e), FLU →
/// FRD (y and z negated). `None` for global and body frames.
#[allow(deprecated)]
pub fn local_to_ned_like(frame: MavFrame) -> Option<Rotation3<f64>> {
    use MavFrame::*;
    match frame {
        // LOCAL_NED; MOCAP_NED, VISION_NED, ESTIM_NED (14, 16, 18, deprecated names); LOCAL_FRD
        MAV_FRAME_LOCAL_NED
        | MAV_FRAME_RESERVED_14
        | MAV_FRAME_RESERVED_16
        | MAV_FRAME_RESERVED_18
        | MAV_FRAME_LOCAL_FRD => Some(Rotation3::identity()),
        // LOCAL_ENU; MOCAP_ENU, VISION_ENU, ESTIM_ENU (15, 17, 19)
        MAV_FRAME_LOCAL_ENU
        | MAV_FRAME_RESERVED_15
        | MAV_FRAME_RESERVED_17
        | MAV_FRAME_RESERVED_19 => Some(rot(Matrix3::new(
            0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0,
        ))),
        MAV_FRAME_LOCAL_FLU => Some(rot(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))),
        _ => None,
    }
}

/// Rotation taking body FRD coordinates into the coordinates of a MAVLink body
/// (child) frame: identity for `BODY_FRD` (and the deprecated `BODY_NED`,
/// `BODY_OFFSET_NED`), y and z negated for `BODY_FLU` (13). `None` otherwise.
#[allow(deprecated)]
pub fn frd_to_child(child: MavFrame) -> Option<Rotation3<f64>> {
    use MavFrame::*;
    match child {
        MAV_FRAME_BODY_FRD | MAV_FRAME_BODY_NED | MAV_FRAME_BODY_OFFSET_NED => {
            Some(Rotation3::identity())
        }
        MAV_FRAME_RESERVED_13 => Some(rot(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))),
        _ => None,
    }
}

/// Why a pose is invalid.
#[derive(Clone, Debug, PartialEq)]
pub enum Invalid {
    /// `ODOMETRY.quality` below the minimum (tracking lost: −1 means failed).
    LowQuality(i8),
    /// The sender's `reset_counter` changed `samples_ago` samples ago.
    Reset { samples_ago: u32 },
    /// A value was NaN or infinite, or the quaternion was far from unit length.
    NonFinite,
    /// A frame this module does not convert.
    UnsupportedFrame(String),
}

/// Which message a pose came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseKind {
    Odometry,
    VisionPositionEstimate,
}

/// One received pose.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSample {
    /// In the fixed frame; `valid` false when `invalid` is set.
    pub pose: Pose,
    pub invalid: Option<Invalid>,
    pub kind: PoseKind,
    /// `CLOCK_MONOTONIC` ns at reception.
    pub arrival_ns: u64,
    /// The sender's time stamp, µs (its boot time or UNIX time; 0: not set).
    pub sender_time_us: u64,
    /// Estimated `arrival − sender` clock offset at minimum delay, ns (0 when the
    /// sender sets no time).
    pub clock_offset_ns: i64,
    /// How much later than the fastest recent sample this one arrived, ns.
    pub excess_delay_ns: u64,
    /// `ODOMETRY.quality` (0 for `VISION_POSITION_ESTIMATE`).
    pub quality: i8,
    pub reset_counter: u8,
    pub system_id: u8,
}

/// Counters of the pose conversion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C)]
pub struct PoseStats {
    /// Pose messages converted (valid or not).
    pub poses: u64,
    pub valid: u64,
    /// Rejected for quality below the minimum (tracking loss).
    pub low_quality: u64,
    /// Origin resets seen (`reset_counter` changes).
    pub resets: u64,
    pub non_finite: u64,
    pub unsupported_frame: u64,
    /// Pose messages from a system other than `source_system` (ignored).
    pub foreign: u64,
    /// Sender clock steps (see `SenderClock`).
    pub clock_jumps: u64,
    /// `frame_id` and `child_frame_id` of the last ODOMETRY (for bring-up).
    pub last_frame_id: u32,
    pub last_child_frame_id: u32,
}

/// Parameters of the pose input.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseConfig {
    pub link: MavConfig,
    pub alignment: FrameAlignment,
    /// Minimum `ODOMETRY.quality` (−1 ..= 100; default 0: good or unknown).
    pub min_quality: i8,
    /// Samples marked invalid from an origin reset on (≥ 1; default 1).
    pub reset_hold_samples: u32,
    /// Accept poses only from this system id (default: any).
    pub source_system: Option<u8>,
}

impl PoseConfig {
    pub fn new(address: impl Into<String>) -> Self {
        Self {
            link: MavConfig::new(address),
            alignment: FrameAlignment::default(),
            min_quality: 0,
            reset_hold_samples: 1,
            source_system: None,
        }
    }
}

/// Turns pose messages into [`PoseSample`]s (pure apart from the arrival stamps it is
/// given: testable without sockets).
#[derive(Clone, Debug)]
pub struct PoseTracker {
    alignment: FrameAlignment,
    min_quality: i8,
    reset_hold: u32,
    source_system: Option<u8>,
    last_reset: [Option<u8>; 2],
    hold: [u32; 2],
    clock: SenderClock,
    pub stats: PoseStats,
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn quaternion(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    );
    let n = q.norm();
    (n.is_finite() && (0.9..=1.1).contains(&n)).then(|| UnitQuaternion::from_quaternion(q))
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z))
}

/// The local pose of an ODOMETRY message, or why it cannot be converted.
pub fn odometry_local(o: &ODOMETRY_DATA) -> std::result::Result<LocalPose, Invalid> {
    let vals = [o.x, o.y, o.z, o.vx, o.vy, o.vz];
    if !finite(&vals) || !finite(&o.q) {
        return Err(Invalid::NonFinite);
    }
    let Some(c) = local_to_ned_like(o.frame_id) else {
        return Err(Invalid::UnsupportedFrame(format!(
            "frame_id {:?}",
            o.frame_id
        )));
    };
    let q_msg = quaternion(o.q).ok_or(Invalid::NonFinite)?;
    let v_msg = v3(o.vx, o.vy, o.vz);
    let (q_lb, v_l) = if let Some(b) = frd_to_child(o.child_frame_id) {
        // q_msg rotates child-body vectors into the message's local frame
        let c_q = UnitQuaternion::from_rotation_matrix(&c);
        let q_lb = c_q * q_msg * UnitQuaternion::from_rotation_matrix(&b);
        (q_lb, c * (q_msg * v_msg))
    } else if let Some(cv) = local_to_ned_like(o.child_frame_id) {
        // velocity given in a local frame
        let c_q = UnitQuaternion::from_rotation_matrix(&c);
        (c_q * q_msg, cv * v_msg)
    } else {
        return Err(Invalid::UnsupportedFrame(format!(
            "child_frame_id {:?}",
            o.child_frame_id
        )));
    };
    Ok(LocalPose::new(c * v3(o.x, o.y, o.z), v_l, q_lb))
}

/// The local pose (`v_l = 0`) of a VISION_POSITION_ESTIMATE (local NED, Z-Y-X Euler
/// angles).
pub fn vision_local(m: &VISION_POSITION_ESTIMATE_DATA) -> std::result::Result<LocalPose, Invalid> {
    if !finite(&[m.x, m.y, m.z, m.roll, m.pitch, m.yaw]) {
        return Err(Invalid::NonFinite);
    }
    let q =
        UnitQuaternion::from_euler_angles(f64::from(m.roll), f64::from(m.pitch), f64::from(m.yaw));
    Ok(LocalPose::new(v3(m.x, m.y, m.z), Vector3::zeros(), q))
}

impl PoseTracker {
    pub fn new(cfg: &PoseConfig) -> Self {
        Self {
            alignment: cfg.alignment,
            min_quality: cfg.min_quality,
            reset_hold: cfg.reset_hold_samples.max(1),
            source_system: cfg.source_system,
            last_reset: [None; 2],
            hold: [0; 2],
            clock: SenderClock::new(1_000_000_000),
            stats: PoseStats::default(),
        }
    }

    /// The pose of a received frame; `None` for other messages or foreign senders.
    pub fn handle(&mut self, m: &MavIn) -> Option<PoseSample> {
        let system = u8::try_from(m.header.system_id).unwrap_or(u8::MAX);
        let (kind, time_us, reset, quality, local) = match &m.msg {
            MavMessage::ODOMETRY(o) => {
                self.stats.last_frame_id = o.frame_id as u32;
                self.stats.last_child_frame_id = o.child_frame_id as u32;
                (
                    PoseKind::Odometry,
                    o.time_usec,
                    o.reset_counter,
                    o.quality,
                    odometry_local(o),
                )
            }
            MavMessage::VISION_POSITION_ESTIMATE(v) => (
                PoseKind::VisionPositionEstimate,
                v.usec,
                v.reset_counter,
                0,
                vision_local(v),
            ),
            _ => return None,
        };
        if self.source_system.is_some_and(|s| s != system) {
            self.stats.foreign += 1;
            return None;
        }
        self.stats.poses += 1;
        let k = kind as usize;
        if self.last_reset[k].is_some_and(|r| r != reset) {
            self.stats.resets += 1;
            self.hold[k] = self.reset_hold;
        }
        self.last_reset[k] = Some(reset);
        let (clock_offset_ns, excess_delay_ns) = if time_us > 0 {
            let jumps = self.clock.jumps;
            let r = self
                .clock
                .observe(time_us.saturating_mul(1000), m.arrival_ns);
            self.stats.clock_jumps += self.clock.jumps - jumps;
            r
        } else {
            (0, 0)
        };
        let mut invalid = None;
        let mut pose = match local {
            Ok(l) => self.alignment.to_fixed(&l),
            Err(why) => {
                match why {
                    Invalid::NonFinite => self.stats.non_finite += 1,
                    _ => self.stats.unsupported_frame += 1,
                }
                invalid = Some(why);
                Pose::default()
            }
        };
        if invalid.is_none() && self.hold[k] > 0 {
            invalid = Some(Invalid::Reset {
                samples_ago: self.reset_hold - self.hold[k],
            });
        }
        self.hold[k] = self.hold[k].saturating_sub(1);
        if invalid.is_none() && kind == PoseKind::Odometry && quality < self.min_quality {
            self.stats.low_quality += 1;
            invalid = Some(Invalid::LowQuality(quality));
        }
        pose.valid = invalid.is_none();
        self.stats.valid += u64::from(pose.valid);
        Some(PoseSample {
            pose,
            invalid,
            kind,
            arrival_ns: m.arrival_ns,
            sender_time_us: time_us,
            clock_offset_ns,
            excess_delay_ns,
            quality,
            reset_counter: reset,
            system_id: system,
        })
    }
}

/// The pose source driver: a [`MavLink`] and a [`PoseTracker`].
pub struct PoseInput {
    link: MavLink,
    tracker: PoseTracker,
}

impl PoseInput {
    pub fn open(cfg: PoseConfig) -> Result<Self> {
        if !(-1..=100).contains(&cfg.min_quality) {
            return Err(crate::error::DriverError::invalid(
                &cfg.link.address,
                "min_quality",
                "must be -1 ..= 100",
            ));
        }
        let tracker = PoseTracker::new(&cfg);
        Ok(Self {
            link: MavLink::open(cfg.link)?,
            tracker,
        })
    }

    pub fn link(&self) -> &MavLink {
        &self.link
    }

    pub fn stats(&self) -> (MavStats, PoseStats) {
        (self.link.stats(), self.tracker.stats)
    }

    /// One wait of the link; `on_pose` for every pose message received.
    pub fn poll(&mut self, mut on_pose: impl FnMut(PoseSample)) -> MavPoll {
        let tracker = &mut self.tracker;
        self.link.poll(|m| {
            if let Some(s) = tracker.handle(m) {
                on_pose(s);
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    fn at(p: Vector3<f64>) -> Pose {
        FrameAlignment::default().to_fixed(&LocalPose::new(
            p,
            Vector3::zeros(),
            UnitQuaternion::identity(),
        ))
    }

    #[test]
    fn translations_along_each_ned_axis() {
        // facing the marker (North = towards it): 1 m North is 1 m closer
        assert!(close(
            at(Vector3::x()).p_fixed,
            Vector3::new(0.0, 0.0, -1.0)
        ));
        // East = to the right of a drone facing the marker
        assert!(close(at(Vector3::y()).p_fixed, Vector3::new(1.0, 0.0, 0.0)));
        // Down = lower altitude
        assert!(close(
            at(Vector3::z()).p_fixed,
            Vector3::new(0.0, -1.0, 0.0)
        ));
        // with the VIO origin 4 m in front of the marker, 0.1 m high
        let a = FrameAlignment {
            origin_fixed: Vector3::new(0.0, 0.1, 4.0),
            yaw0: 0.0,
        };
        let p = a.to_fixed(&LocalPose::new(
            Vector3::new(1.0, 2.0, -1.5),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        ));
        assert!(close(p.p_fixed, Vector3::new(2.0, 1.6, 3.0)));
        assert!(p.valid);
        assert_eq!(p.psi, 0.0, "identity attitude faces the marker");
    }

    #[test]
    fn yaw_of_90_degrees() {
        // NED yaw +90°: the nose turns from North to East, i.e. to the right of the
        // marker direction: nose along +x_f, heading ψ = −π/2 (ψ is counter-clockwise)
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2);
        let p = FrameAlignment::default().to_fixed(&LocalPose::new(
            Vector3::zeros(),
            Vector3::zeros(),
            q,
        ));
        assert!(close(p.q_fixed_body * Vector3::x(), Vector3::x()));
        assert!(
            close(p.q_fixed_body * Vector3::z(), -Vector3::y()),
            "body down is still down"
        );
        assert!((p.psi + FRAC_PI_2).abs() < 1e-12, "{}", p.psi);
        // a body-frame velocity forward then moves along +x_f
        let o = ODOMETRY_DATA {
            q: [
                libm::cos(FRAC_PI_2 / 2.0) as f32,
                0.0,
                0.0,
                libm::sin(FRAC_PI_2 / 2.0) as f32,
            ],
            vx: 1.0,
            frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::DEFAULT
        };
        let f = FrameAlignment::default().to_fixed(&odometry_local(&o).unwrap());
        assert!((f.v_fixed - Vector3::x()).norm() < 1e-6, "{:?}", f.v_fixed);
        // the same turn as a sender yaw offset: a VIO whose x axis points 90° right
        // of the marker direction reports 1 m forward as 1 m to the right
        let a = FrameAlignment {
            origin_fixed: Vector3::zeros(),
            yaw0: FRAC_PI_2,
        };
        let p = a.to_fixed(&LocalPose::new(
            Vector3::x(),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        ));
        assert!(close(p.p_fixed, Vector3::x()));
    }

    #[test]
    fn pitch_nose_up() {
        // pitch +30°: nose up; in the fixed frame the nose points towards the marker
        // (−z) and up (+y)
        let th = 30f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(0.0, th, 0.0);
        let p = FrameAlignment::default().to_fixed(&LocalPose::new(
            Vector3::zeros(),
            Vector3::zeros(),
            q,
        ));
        let nose = p.q_fixed_body * Vector3::x();
        assert!(
            close(nose, Vector3::new(0.0, libm::sin(th), -libm::cos(th))),
            "{nose:?}"
        );
        assert!(p.psi.abs() < 1e-12);
        // roll +20°: right side down; body y (right) goes to +x and down
        let ph = 20f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(ph, 0.0, 0.0);
        let p = FrameAlignment::default().to_fixed(&LocalPose::new(
            Vector3::zeros(),
            Vector3::zeros(),
            q,
        ));
        assert!(close(
            p.q_fixed_body * Vector3::y(),
            Vector3::new(libm::cos(ph), -libm::sin(ph), 0.0)
        ));
    }

    #[test]
    fn round_trip_fixed_local_fixed() {
        let a = FrameAlignment {
            origin_fixed: Vector3::new(0.3, -0.2, 5.0),
            yaw0: 0.7,
        };
        for k in 0..50 {
            let t = f64::from(k);
            let pose = Pose {
                p_fixed: Vector3::new(libm::sin(t), 0.5 * libm::cos(t), 3.0 + 0.1 * t),
                v_fixed: Vector3::new(0.2 * libm::cos(t), -0.1, libm::sin(t)),
                q_fixed_body: UnitQuaternion::from_euler_angles(
                    0.1 * libm::sin(t),
                    0.2 * libm::cos(t),
                    0.37 * t,
                ),
                psi: 0.0,
                valid: true,
            };
            let back = a.to_fixed(&a.to_local(&pose));
            assert!((back.p_fixed - pose.p_fixed).norm() < 1e-12);
            assert!((back.v_fixed - pose.v_fixed).norm() < 1e-12);
            assert!(back.q_fixed_body.angle_to(&pose.q_fixed_body) < 1e-9);
            assert!((back.psi - heading_fixed(&pose.q_fixed_body)).abs() < 1e-9);
        }
    }

    #[test]
    fn enu_and_flu_senders_agree_with_ned() {
        // 1 m North, 2 m East, 3 m up, nose East, as NED/FRD and as ENU/FLU
        let yaw = FRAC_PI_2;
        let ned = ODOMETRY_DATA {
            x: 1.0,
            y: 2.0,
            z: -3.0,
            q: [
                libm::cos(yaw / 2.0) as f32,
                0.0,
                0.0,
                libm::sin(yaw / 2.0) as f32,
            ],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::DEFAULT
        };
        // ENU: x East, y North, z up; FLU body with nose East has ENU yaw 0: identity
        #[allow(deprecated)]
        let enu = ODOMETRY_DATA {
            x: 2.0,
            y: 1.0,
            z: 3.0,
            q: [1.0, 0.0, 0.0, 0.0],
            frame_id: MavFrame::MAV_FRAME_LOCAL_ENU,
            child_frame_id: MavFrame::MAV_FRAME_RESERVED_13,
            ..ODOMETRY_DATA::DEFAULT
        };
        let (a, b) = (odometry_local(&ned).unwrap(), odometry_local(&enu).unwrap());
        assert!(
            (a.p_l - b.p_l).norm() < 1e-6 && a.q_lb.angle_to(&b.q_lb) < 1e-6,
            "{a:?} {b:?}"
        );
        let global = ODOMETRY_DATA {
            frame_id: MavFrame::MAV_FRAME_GLOBAL,
            ..ned
        };
        assert!(matches!(
            odometry_local(&global),
            Err(Invalid::UnsupportedFrame(_))
        ));
        let nan = ODOMETRY_DATA { x: f32::NAN, ..ned };
        assert_eq!(odometry_local(&nan), Err(Invalid::NonFinite));
        let not_unit = ODOMETRY_DATA { q: [0.0; 4], ..ned };
        assert_eq!(odometry_local(&not_unit), Err(Invalid::NonFinite));
    }

    fn msg(m: MavMessage, arrival_ns: u64) -> MavIn {
        MavIn {
            header: mavlink::MavHeader {
                system_id: 1,
                component_id: 197,
                sequence: 0,
            },
            version: mavlink::MavlinkVersion::V2,
            msg: m,
            arrival_ns,
        }
    }

    #[test]
    fn quality_resets_and_clock() {
        let mut t = PoseTracker::new(&PoseConfig {
            reset_hold_samples: 2,
            min_quality: 10,
            ..PoseConfig::new("udpin:127.0.0.1:0")
        });
        let odo = |q: i8, reset: u8, us: u64| {
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: us,
                q: [1.0, 0.0, 0.0, 0.0],
                quality: q,
                reset_counter: reset,
                frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                ..ODOMETRY_DATA::DEFAULT
            })
        };
        let base = 7_000_000_000u64;
        let s = t
            .handle(&msg(odo(50, 3, 1_000), base + 1_000_000 + 2_000_000))
            .unwrap();
        assert!(
            s.pose.valid && s.invalid.is_none(),
            "first sample sets the reset baseline"
        );
        assert_eq!(s.clock_offset_ns, (base + 2_000_000) as i64);
        let s = t
            .handle(&msg(odo(5, 3, 2_000), base + 2_000_000 + 2_500_000))
            .unwrap();
        assert_eq!(s.invalid, Some(Invalid::LowQuality(5)));
        assert!(!s.pose.valid);
        assert_eq!(s.excess_delay_ns, 500_000);
        let s = t
            .handle(&msg(odo(-1, 3, 3_000), base + 3_000_000 + 2_000_000))
            .unwrap();
        assert_eq!(s.invalid, Some(Invalid::LowQuality(-1)), "failed odometry");
        let s = t
            .handle(&msg(odo(80, 4, 4_000), base + 4_000_000 + 2_000_000))
            .unwrap();
        assert_eq!(s.invalid, Some(Invalid::Reset { samples_ago: 0 }));
        let s = t
            .handle(&msg(odo(80, 4, 5_000), base + 5_000_000 + 2_000_000))
            .unwrap();
        assert_eq!(s.invalid, Some(Invalid::Reset { samples_ago: 1 }));
        let s = t
            .handle(&msg(odo(80, 4, 6_000), base + 6_000_000 + 2_000_000))
            .unwrap();
        assert!(s.pose.valid);
        let st = t.stats;
        assert_eq!(
            (st.poses, st.valid, st.low_quality, st.resets),
            (6, 2, 2, 1)
        );
        // VISION_POSITION_ESTIMATE has no quality: not rejected by min_quality
        let v = MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
            x: 1.0,
            ..VISION_POSITION_ESTIMATE_DATA::DEFAULT
        });
        let s = t.handle(&msg(v, base)).unwrap();
        assert!(s.pose.valid);
        assert!(close(s.pose.p_fixed, Vector3::new(0.0, 0.0, -1.0)));
        // other messages are not poses
        let hb = MavMessage::HEARTBEAT(mavlink::dialects::common::HEARTBEAT_DATA::DEFAULT);
        assert!(t.handle(&msg(hb, base)).is_none());
    }
}
