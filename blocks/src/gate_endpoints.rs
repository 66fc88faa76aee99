//! Crossing-gate method with generic orientation (thesis 5.5, eqs. 5.4-5.14): from
//! the pose of a gate tag seen by the camera and the body pose at the same instant,
//! the gate's position, the desired crossing heading ψ_d^f and the two endpoints
//! E1 (before the gate) and E2 (after it) in the fixed frame.
//!
//! This is a pure function used by the `planner_core` block (5.6.1); it is not a block.
//!
//! # Frames (see `dart_framework::msg::frames`)
//! * fixed `f`: x horizontal, **y altitude up**, **z from the origin marker towards the
//!   drone**; heading ψ about +y_fixed, 0 when the nose points along −z_fixed.
//! * body `b`: FRD, origin at the centre of thrust.
//! * camera `cam`: x right, y down, z forward (optical axis). DART-2's gate camera is
//!   body-fixed and looks forward: `q_cam_body` = `frames::r_cam_body()`.
//! * gate `gate`: the gate tag frame, x right, y up, z out of the tag face towards the
//!   approaching drone. Gates are vertical (z_gate horizontal); the drone crosses along
//!   −z_gate.
//! * gate heading frame `h`: the gate frame rotated only about the altitude axis by the
//!   gate's heading (the frame 5.7-5.9 intend): y_h = +y_fixed, z_h = the horizontal
//!   projection of z_gate. The offsets O1, O2 are given in it: O = (0, 0, +1) m is 1 m in
//!   front of the gate (approach side), (0, 0, −1) m is 1 m behind it.
//!
//! # Equations, as implemented (column vectors, `R_a_b` maps b-vectors into a)
//! * (5.4) ψ_d^f = ψ_b^f + ψ_g^c. Implemented exactly as the heading of a nose pointing
//!   along −z_gate expressed in the fixed frame, z_gate^f = R_fixed_body R_body_cam
//!   z_gate^cam: ψ_d = atan2(z_gate^f.x, z_gate^f.z). The relative heading ψ_g^c is then
//!   defined as wrap(ψ_d − ψ_b^f), so (5.4) holds by construction. The thesis reads ψ_g^c
//!   off the camera image alone; that equals ours only when the body is level (roll =
//!   pitch = 0) and the camera looks along the body's nose. Level case, from the gate
//!   normal n = z_gate^cam: ψ_g^c = atan2(n.x, −n.z) ([`psi_gate_cam_level`]).
//! * (5.5, 5.6) O1, O2: constant offsets, here in the gate heading frame `h`.
//! * (5.7-5.9) rotate the offsets by the gate heading: O_i^f = R_y(ψ_d) O_i
//!   (`frames::rot_heading`), then into the camera: O_i^c = R_cam_body R_body_fixed O_i^f.
//! * (5.10) E_i^c = P_id^c + O_i^c.
//! * (5.11) E_i^g := R_fixed_body (R_body_cam E_i^c + Q_cb): the vector from the centre of
//!   thrust to the endpoint, in fixed axes (the thesis calls it "gate frame").
//! * (5.13) E_i^f = P_b^f + E_i^g.
//! * (5.14) compact: E_i^f = P_b^f + R_fb (R_bc (P_id^c + R_cb R_bf R_y(ψ_d) O_i) + Q_cb),
//!   which simplifies to P_gate^f + R_y(ψ_d) O_i with
//!   P_gate^f = P_b^f + R_fb (R_bc P_id^c + Q_cb).
//!
//! # Where the printed thesis formulas differ from the geometry
//! 1. (5.4) is exact only for a level body with a forward camera; under roll/pitch the
//!    heading seen in the image is not the heading difference about the altitude axis.
//!    We compute ψ_d from the full rotation chain (the tests use 0.2 rad roll/pitch).
//! 2. (5.7) prints R_y(ψ)^{-1} = [c 0 s; 0 1 0; −s 0 c], which is the ordinary R_y(+ψ);
//!    (5.8, 5.9) then multiply a *row* vector by it, O R = R^T O, i.e. R_y(−ψ) applied to
//!    a column vector. In our frames the offset frame is carried into the fixed frame by
//!    R_y(+ψ_d) about +y_fixed. A single rotation about the altitude axis cannot map into
//!    the camera frame: even for a level body the camera's y points down and its z away
//!    from the drone, so O^c = diag(1, −1, −1) R_y(ψ_g^c) O when level, and the full
//!    R_cam_body R_body_fixed R_y(ψ_d) in general.
//! 3. (5.11) adds Q_cb in camera axes and multiplies the row vector by R_xyz of (5.12).
//!    That matrix is (R_x(θ) R_y(ψ) R_z(φ))^T, so the row product applies
//!    R_x(θ) R_y(ψ) R_z(φ), the transpose of what the same matrix does to the column
//!    vector in (4.8); both cannot map body into fixed. It also skips the camera→body
//!    axis permutation (camera z forward = body x). We use R_fixed_body R_body_cam, and
//!    our `q_cb` is the camera's optical centre in the **body** frame (FRD), m (the
//!    thesis's camera-axes Q_cb is R_cam_body q_cb). What 5.11 calls E^g is not in the gate
//!    frame; it is the body→endpoint vector in fixed axes.
//! 4. (5.13) prints E^f = P_b^f − E^g. P − v reverses all three axes of v, which no
//!    rotation does (it is an improper transform); with E^g the body→endpoint vector in
//!    fixed axes the translation is a **plus**.
//!
//! # Safe behaviour
//! [`gate_endpoints`] returns `None` on non-finite inputs or when the gate normal is
//! almost vertical (horizontal part < [`MIN_HORIZONTAL_NORMAL`]: the heading is then
//! undefined and the gate cannot be vertical as 5.5 assumes); callers drop the
//! detection.

use dart_framework::msg::frames::{heading_fixed, r_cam_body, rot_heading, wrap_pi};
use nalgebra::{UnitQuaternion, Vector3};

/// Smallest horizontal component of the unit gate normal accepted (sin 60°'s
/// complement: the gate may lean at most about 60 degrees from vertical).
pub const MIN_HORIZONTAL_NORMAL: f64 = 0.5;

/// Pose of the body (centre of thrust) in the fixed frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPose {
    /// P_b^f, m.
    pub p_fixed: Vector3<f64>,
    /// Attitude: rotates body vectors into the fixed frame.
    pub q_fixed_body: UnitQuaternion<f64>,
}

/// How the gate camera is mounted on the body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraMount {
    /// Rotates body vectors into the camera frame.
    pub q_cam_body: UnitQuaternion<f64>,
    /// Q_cb: the camera's optical centre in the body frame (FRD), m.
    pub q_cb: Vector3<f64>,
}

impl CameraMount {
    /// DART-2's body-fixed, forward-looking camera (`frames::r_cam_body`) at `q_cb`.
    pub fn forward(q_cb: Vector3<f64>) -> Self {
        Self {
            q_cam_body: UnitQuaternion::from_rotation_matrix(&r_cam_body()),
            q_cb,
        }
    }
}

/// Result of the crossing-gate method, fixed frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GateEndpoints {
    /// E1^f: first endpoint (before the gate for O1 = (0, 0, +d)), m.
    pub e1_fixed: Vector3<f64>,
    /// E2^f: second endpoint, m.
    pub e2_fixed: Vector3<f64>,
    /// ψ_d^f: heading that crosses the gate (nose along −z_gate), rad, in (−π, π].
    pub psi_d: f64,
    /// P_id^f: the gate tag centre, m.
    pub p_gate_fixed: Vector3<f64>,
    /// ψ_g^c = wrap(ψ_d − ψ_b^f), the relative heading that makes (5.4) exact, rad.
    pub psi_gate_cam: f64,
}

/// The thesis's ψ_g^c read from the image alone (valid for a level body and a forward
/// camera): the heading, relative to the camera's optical axis and counter-clockwise
/// seen from above, of a nose pointing along −z_gate; n = z_gate in the camera frame.
pub fn psi_gate_cam_level(q_cam_gate: &UnitQuaternion<f64>) -> f64 {
    let n = q_cam_gate * Vector3::z();
    // forward = +z_cam, left = −x_cam (level camera): nose = −n
    libm::atan2(n.x, -n.z)
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn finite_q(q: &UnitQuaternion<f64>) -> bool {
    q.coords.iter().all(|c| c.is_finite())
}

/// The crossing-gate method (5.4-5.14) in our frames; see the module documentation.
///
/// `p_gate_cam`, `q_cam_gate`: the gate tag's pose in the camera frame (P_id^c and the
/// gate axes in camera axes); `body`: the body pose **at the capture instant** of the
/// image (5.4's "same iteration"); `o1`, `o2`: offsets in the gate heading frame, m.
pub fn gate_endpoints(
    p_gate_cam: &Vector3<f64>,
    q_cam_gate: &UnitQuaternion<f64>,
    body: &BodyPose,
    mount: &CameraMount,
    o1: &Vector3<f64>,
    o2: &Vector3<f64>,
) -> Option<GateEndpoints> {
    let all_finite = finite(p_gate_cam)
        && finite_q(q_cam_gate)
        && finite(&body.p_fixed)
        && finite_q(&body.q_fixed_body)
        && finite_q(&mount.q_cam_body)
        && finite(&mount.q_cb)
        && finite(o1)
        && finite(o2);
    if !all_finite {
        return None;
    }
    let q_body_cam = mount.q_cam_body.inverse();
    let q_fixed_cam = body.q_fixed_body * q_body_cam;

    // (5.4): ψ_d^f from the gate normal in the fixed frame; ψ_g^c = ψ_d − ψ_b^f.
    let n_fixed = q_fixed_cam * (q_cam_gate * Vector3::z());
    if libm::hypot(n_fixed.x, n_fixed.z) < MIN_HORIZONTAL_NORMAL {
        return None;
    }
    let psi_d = wrap_pi(libm::atan2(n_fixed.x, n_fixed.z));
    let psi_b = heading_fixed(&body.q_fixed_body);
    let psi_gate_cam = wrap_pi(psi_d - psi_b);

    // (5.7-5.9): offsets from the gate heading frame into the fixed frame (R_y(ψ_d)),
    // then into the camera frame through the body (not a rotation about one axis).
    let r_fixed_h = rot_heading(psi_d);
    let q_cam_fixed = q_fixed_cam.inverse();
    let o1_cam = q_cam_fixed * (r_fixed_h * o1);
    let o2_cam = q_cam_fixed * (r_fixed_h * o2);

    // (5.10): endpoints in the camera frame.
    let e1_cam = p_gate_cam + o1_cam;
    let e2_cam = p_gate_cam + o2_cam;

    // (5.11, 5.12): body→endpoint vectors in fixed axes (the thesis's "E^g").
    let to_fixed = |v_cam: &Vector3<f64>| body.q_fixed_body * (q_body_cam * v_cam + mount.q_cb);
    let e1_g = to_fixed(&e1_cam);
    let e2_g = to_fixed(&e2_cam);
    let gate_g = to_fixed(p_gate_cam);

    // (5.13, 5.14): translate by the body position (a plus, see the module doc).
    Some(GateEndpoints {
        e1_fixed: body.p_fixed + e1_g,
        e2_fixed: body.p_fixed + e2_g,
        psi_d,
        p_gate_fixed: body.p_fixed + gate_g,
        psi_gate_cam,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::msg::frames::q_fixed_body_level;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A vertical gate at `p` whose face normal (z_gate) has heading `yaw` about +y_fixed:
    /// gate axes = fixed axes rotated by `yaw` about the altitude axis.
    fn gate_world(p: Vector3<f64>, yaw: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
        (p, rot_heading(yaw))
    }

    /// A body pose with heading ψ, then pitch (about body y) and roll (about body x).
    fn body(p: Vector3<f64>, psi: f64, roll: f64, pitch: f64) -> BodyPose {
        let q = q_fixed_body_level(psi)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
        BodyPose {
            p_fixed: p,
            q_fixed_body: q,
        }
    }

    /// What the camera sees: the gate's pose in the camera frame, computed from the
    /// world independently of the function under test.
    fn observe(
        gate: &(Vector3<f64>, UnitQuaternion<f64>),
        b: &BodyPose,
        m: &CameraMount,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let q_fixed_cam = b.q_fixed_body * m.q_cam_body.inverse();
        let p_cam_fixed = b.p_fixed + b.q_fixed_body * m.q_cb;
        let p_gate_cam = q_fixed_cam.inverse() * (gate.0 - p_cam_fixed);
        let q_cam_gate = q_fixed_cam.inverse() * gate.1;
        (p_gate_cam, q_cam_gate)
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn endpoints_recovered_for_many_gate_and_drone_poses() {
        let m = CameraMount::forward(Vector3::new(0.12, -0.01, 0.03));
        let o1 = Vector3::new(0.0, 0.0, 1.0);
        let o2 = Vector3::new(0.0, 0.0, -1.0);
        for gate_yaw in [0.0, 0.4, -0.9, FRAC_PI_2, 2.5, PI] {
            let p_gate = Vector3::new(1.5, 1.2, -3.0);
            let gate = gate_world(p_gate, gate_yaw);
            // expected, by hand: the normal is (sin yaw, 0, cos yaw); E = P ± normal
            let n = Vector3::new(libm::sin(gate_yaw), 0.0, libm::cos(gate_yaw));
            let e1 = p_gate + n;
            let e2 = p_gate - n;
            for (psi_b, roll, pitch) in [
                (gate_yaw, 0.0, 0.0),
                (gate_yaw + 0.3, 0.2, -0.15),
                (gate_yaw - 0.5, -0.1, 0.2),
            ] {
                // the drone 3 m in front of the gate, looking roughly at it
                let p_b = p_gate + 3.0 * n + Vector3::new(0.2, -0.3, 0.0);
                let b = body(p_b, psi_b, roll, pitch);
                let (pc, qc) = observe(&gate, &b, &m);
                assert!(pc.z > 0.0, "gate in front of the camera");
                let r = gate_endpoints(&pc, &qc, &b, &m, &o1, &o2).unwrap();
                assert!(close(&r.p_gate_fixed, &p_gate, 1e-9), "{r:?}");
                assert!(close(&r.e1_fixed, &e1, 1e-9), "{:?} vs {e1:?}", r.e1_fixed);
                assert!(close(&r.e2_fixed, &e2, 1e-9), "{:?} vs {e2:?}", r.e2_fixed);
                assert!(wrap_pi(r.psi_d - gate_yaw).abs() < 1e-9, "{}", r.psi_d);
                // (5.4) holds exactly with our ψ_g^c
                let psi_b_true = heading_fixed(&b.q_fixed_body);
                assert!(wrap_pi(psi_b_true + r.psi_gate_cam - r.psi_d).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn crossing_heading_faces_through_the_gate() {
        // A gate facing the origin marker's way (yaw 0): crossing means flying towards the
        // marker, i.e. ψ_d = 0, and E1 is on the +z side (approach), E2 on the −z side.
        let m = CameraMount::forward(Vector3::zeros());
        let gate = gate_world(Vector3::new(0.0, 1.0, 2.0), 0.0);
        let b = body(Vector3::new(0.0, 1.0, 5.0), 0.0, 0.0, 0.0);
        let (pc, qc) = observe(&gate, &b, &m);
        // the camera sees the gate straight ahead, 3 m away, facing it
        assert!(close(&pc, &Vector3::new(0.0, 0.0, 3.0), 1e-12));
        assert!(close(&(qc * Vector3::z()), &-Vector3::z(), 1e-12));
        assert_eq!(psi_gate_cam_level(&qc), 0.0);
        let r = gate_endpoints(
            &pc,
            &qc,
            &b,
            &m,
            &Vector3::new(0.0, 0.0, 1.0),
            &Vector3::new(0.0, 0.0, -1.0),
        )
        .unwrap();
        assert!(close(&r.e1_fixed, &Vector3::new(0.0, 1.0, 3.0), 1e-12));
        assert!(close(&r.e2_fixed, &Vector3::new(0.0, 1.0, 1.0), 1e-12));
        assert!(r.psi_d.abs() < 1e-12);
        // a lateral offset O = (0.5, 0.2, 0) lies to the gate's right and above
        let r = gate_endpoints(
            &pc,
            &qc,
            &b,
            &m,
            &Vector3::new(0.5, 0.2, 0.0),
            &Vector3::zeros(),
        )
        .unwrap();
        assert!(close(&r.e1_fixed, &Vector3::new(0.5, 1.2, 2.0), 1e-12));
    }

    #[test]
    fn level_thesis_heading_matches_and_tilt_breaks_it() {
        let m = CameraMount::forward(Vector3::zeros());
        let gate = gate_world(Vector3::new(0.0, 1.0, 0.0), 0.7);
        let n = Vector3::new(libm::sin(0.7f64), 0.0, libm::cos(0.7f64));
        // level: the image-only ψ_g^c of (5.4) is right
        let b = body(Vector3::new(0.0, 1.0, 0.0) + 3.0 * n, 0.2, 0.0, 0.0);
        let (_, qc) = observe(&gate, &b, &m);
        assert!((psi_gate_cam_level(&qc) - 0.5).abs() < 1e-12);
        // rolled 0.3 rad: the image-only value is off, the full chain is not
        let b = body(Vector3::new(0.0, 1.0, 0.0) + 3.0 * n, 0.2, 0.3, 0.0);
        let (pc, qc) = observe(&gate, &b, &m);
        assert!((psi_gate_cam_level(&qc) - 0.5).abs() > 1e-3);
        let r = gate_endpoints(&pc, &qc, &b, &m, &Vector3::zeros(), &Vector3::zeros()).unwrap();
        assert!((r.psi_d - 0.7).abs() < 1e-12);
    }

    #[test]
    fn result_does_not_depend_on_the_drone_pose() {
        let m = CameraMount::forward(Vector3::new(0.1, 0.0, -0.05));
        let gate = gate_world(Vector3::new(-2.0, 1.5, 1.0), -1.2);
        let o1 = Vector3::new(0.1, 0.0, 1.5);
        let o2 = Vector3::new(0.0, -0.2, -0.8);
        let n = Vector3::new(libm::sin(-1.2f64), 0.0, libm::cos(-1.2f64));
        let b1 = body(Vector3::new(-2.0, 1.5, 1.0) + 4.0 * n, -1.0, 0.1, 0.05);
        let b2 = body(
            Vector3::new(-2.0, 1.5, 1.0) + 2.0 * n + Vector3::new(0.3, 0.4, 0.1),
            -1.5,
            -0.2,
            -0.1,
        );
        let (pc1, qc1) = observe(&gate, &b1, &m);
        let (pc2, qc2) = observe(&gate, &b2, &m);
        assert!((pc1 - pc2).norm() > 1.0, "the camera sees different things");
        let r1 = gate_endpoints(&pc1, &qc1, &b1, &m, &o1, &o2).unwrap();
        let r2 = gate_endpoints(&pc2, &qc2, &b2, &m, &o1, &o2).unwrap();
        assert!(close(&r1.e1_fixed, &r2.e1_fixed, 1e-9));
        assert!(close(&r1.e2_fixed, &r2.e2_fixed, 1e-9));
        assert!(close(&r1.p_gate_fixed, &r2.p_gate_fixed, 1e-9));
        assert!((r1.psi_d - r2.psi_d).abs() < 1e-9);
        // and the offsets are in the gate heading frame: E1 − P = R_y(ψ_d) O1
        assert!(close(
            &(r1.e1_fixed - r1.p_gate_fixed),
            &(rot_heading(-1.2) * o1),
            1e-9
        ));
    }

    #[test]
    fn garbage_is_rejected() {
        let m = CameraMount::forward(Vector3::zeros());
        let b = body(Vector3::new(0.0, 1.0, 3.0), 0.0, 0.0, 0.0);
        let z = Vector3::zeros();
        let q = UnitQuaternion::identity();
        let nan = Vector3::new(f64::NAN, 0.0, 1.0);
        assert!(gate_endpoints(&nan, &q, &b, &m, &z, &z).is_none());
        let mut bad = b;
        bad.p_fixed.y = f64::INFINITY;
        assert!(gate_endpoints(&Vector3::z(), &q, &bad, &m, &z, &z).is_none());
        assert!(gate_endpoints(&Vector3::z(), &q, &b, &m, &nan, &z).is_none());
        // a gate lying flat (normal along the camera's y = vertical) has no heading
        let flat = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
        assert!(gate_endpoints(&Vector3::z(), &flat, &b, &m, &z, &z).is_none());
    }
}
