//! The frames every DART message and block uses (DESIGN.md §4). Identifiers carry
//! them the way the thesis's superscripts do: `p_marker_cam` is the marker's position
//! in the camera frame, `q_fixed_body` rotates body vectors into the fixed frame.
//!
//! * **body** `b`: FRD, x forward, y right, z down, origin at the centre of thrust;
//!   the IMU is aligned with it.
//! * **NED** `ned`: the Madgwick filter's earth frame (4.15: gravity along +z).
//!   North is wherever the filter started, i.e. the initial heading.
//! * **camera** `cam`: OpenCV/pinhole convention, x right, y down, z along the
//!   optical axis. A fixed camera looks forward: z_cam = x_b, x_cam = y_b, y_cam = z_b.
//! * **fixed / marker** `fixed`: the thesis's fixed frame, attached to the reference
//!   marker (chapter 4) or to the mission origin (chapter 5): x horizontal (to the
//!   right of a drone facing the marker), **y altitude (up)**, **z distance from the
//!   marker** (out of the marker plane, towards the drone). Right-handed.
//!   A drone hovering 4 m in front of the marker is at `p_fixed = (0, 0, 4)`.
//! * **gate** `gate`: a gate's tag frame (x right, y up, z out of the tag face, as the
//!   marker frame), its pose given in the camera frame by the vision system.
//!
//! Heading `psi` (the thesis's ψ_b^f) is the rotation of the body about the fixed
//! frame's +y (altitude) axis; ψ = 0 when the drone faces the marker (body x along
//! −z_fixed). This is the rotation about the altitude axis of (5.1-5.2, 5.7).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Rotation taking NED vectors into the fixed frame when North is the initial heading
/// towards the marker: N → −z_fixed, E → +x_fixed, D → −y_fixed.
pub fn r_fixed_ned() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        0.0, 0.0, -1.0, //
        -1.0, 0.0, 0.0,
    ))
}

/// Rotation taking body (FRD) vectors into the camera frame of a forward-looking
/// camera: x_cam = y_b, y_cam = z_b, z_cam = x_b.
pub fn r_cam_body() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0,
    ))
}

/// Attitude of the body in the fixed frame from a NED attitude (North = initial heading).
pub fn q_fixed_body_from_ned(q_ned_body: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&r_fixed_ned()) * q_ned_body
}

/// Heading ψ_b^f about +y_fixed: 0 when body x points along −z_fixed, positive
/// turning the nose from −z towards −x (counter-clockwise seen from above).
pub fn heading_fixed(q_fixed_body: &UnitQuaternion<f64>) -> f64 {
    let fwd = q_fixed_body * Vector3::x();
    libm::atan2(-fwd.x, -fwd.z)
}

/// Rotation by `psi` about +y_fixed (a pure heading, level attitude).
pub fn rot_heading(psi: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), psi)
}

/// The level attitude of a body with heading ψ in the fixed frame.
pub fn q_fixed_body_level(psi: f64) -> UnitQuaternion<f64> {
    rot_heading(psi) * q_fixed_body_from_ned(&UnitQuaternion::identity())
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a - t * (a / t).round();
    if r <= -std::f64::consts::PI { r + t } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn approx_eq(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn fixed_ned_axes() {
        let r = r_fixed_ned();
        assert!(approx_eq(r * Vector3::x(), -Vector3::z()));
        assert!(approx_eq(r * Vector3::y(), Vector3::x()));
        assert!(approx_eq(r * Vector3::z(), -Vector3::y()));
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn camera_looks_forward() {
        let r = r_cam_body();
        assert!(approx_eq(r * Vector3::x(), Vector3::z()));
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn heading_of_level_attitude_round_trips() {
        for psi in [-3.0, -1.0, 0.0, 0.3, 1.5, 3.1] {
            let q = q_fixed_body_level(psi);
            assert!((heading_fixed(&q) - psi).abs() < 1e-12, "{psi}");
        }
        // ψ = 0 faces the marker: nose along −z_fixed, body down along −y_fixed
        let q = q_fixed_body_level(0.0);
        assert!(approx_eq(q * Vector3::x(), -Vector3::z()));
        assert!(approx_eq(q * Vector3::z(), -Vector3::y()));
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
