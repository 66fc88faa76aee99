//! `fcf_cf`: Fixed Camera Frame Complementary Filter (thesis 4.5.1, DART-1.0).
//!
//! The attitude Φ̂ of the body-fixed camera comes from the complementary filter (4.6)
//! `Φ̂_{k+1} = λ (Φ̂_k + T Ω_k) + (1 − λ) Φ_k` of the gyro rates Ω (4.7, input `imu`) and
//! the vision attitude Φ_k of the reference marker (4.5, `markers`), and the position from
//! (4.8, 4.10):
//!
//! `Q̂^f = R_xyz(Φ̂) [Q^c + Q_cb] = R_xyz(Φ̂) Q^b`,
//!
//! with R_xyz of (4.9) ([`crate::position_common::r_xyz`]). Q^c is the marker centre in the
//! camera frame, Q_cb the camera position relative to the centre of thrust (parameter
//! `q_cb`, body FRD, expressed in camera axes as `r_cam_body · q_cb`), so Q^b is the marker
//! relative to the centre of thrust and Q̂^f the same vector in levelled camera axes.
//! Our output is the centre of thrust in the fixed frame: `p_fixed = (−Q̂_x, Q̂_y, Q̂_z)`.
//! Ω: the body gyro mapped into camera axes and through the exact Euler kinematics of (4.9)
//! (the thesis integrates the raw rates, which is the level case). The blend runs once per
//! new vision frame, the gyro prediction at every release; the first vision attitude
//! initialises Φ̂. The heading `psi` and `q_fixed_body` of the pose come from Φ̂.
//!
//! Ports (identical for the four estimators): in `imu` (ImuSample, required), `attitude`
//! (Attitude, optional, ignored here), `markers` (MarkerDetections, required); out `pose`
//! (Pose). Parameters: `marker_id`, `q_cb` (m, body FRD), `lambda` (1, default 0.98),
//! `hold_timeout` (s). Frames, timing (no latency compensation) and safe behaviour: see
//! [`crate::position_common`].

use crate::position_common::{self as pc, AttitudeSource, LawInput, PositionEstimator, r_xyz};
use dart_framework::block::BuildContext;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Params};
use nalgebra::Vector3;

pub const SPEC: BlockSpec = BlockSpec {
    kind: "fcf_cf",
    doc: "FCF-CF position estimator (4.6-4.10): complementary-filtered gyro + vision attitude Φ̂, \
          Q̂^f = R_xyz(Φ̂)(Q^c + Q_cb), mapped to the fixed frame (centre of thrust).",
    inputs: pc::INPUTS,
    outputs: pc::OUTPUTS,
    params: pc::PARAMS,
    rates: pc::RATES,
    default_rate: pc::DEFAULT_RATE,
    build,
    portable: true,
};

/// (4.8): `Q̂^f = R_xyz(Φ̂) (Q^c + Q_cb)`; also the equation of FCF-MF (4.5.3).
pub fn q_hat_f(i: &LawInput) -> Vector3<f64> {
    r_xyz(&i.phi_hat) * (i.q_c + i.q_cb_cam)
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    PositionEstimator::build(p, ctx, q_hat_f, AttitudeSource::Vision)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position_common::testkit::*;
    use dart_framework::msg::{ImuSample, MarkerDetections, Pose};

    #[test]
    fn recovers_the_position_with_a_true_vision_attitude() {
        // fixed camera: the vision attitude is the truth, so (4.8) is exact
        let e = worst_error(&SPEC, Gimbal::Fixed, q_cb_test());
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn hand_case_level_facing_the_marker() {
        // level, 4 m in front, 1 m up, 0.5 m right; camera 0.1 m forward of the centre of
        // thrust: Q^c = (−0.5, 1, 3.9) (marker left, above, ahead), p = (0.5, 1, 4)
        let mut d = MarkerDetections::default();
        d.push(dart_framework::msg::MarkerPose {
            id: 0,
            p_marker_cam: Vector3::new(-0.5, 1.0, 3.9),
            q_cam_marker: nalgebra::UnitQuaternion::from_rotation_matrix(
                &nalgebra::Rotation3::from_matrix(&pc::r_fixed_thesis()),
            ),
        });
        let mut h = Harness::new(&SPEC, &[("q_cb", "(0.1, 0, 0)")], 200);
        h.put(0, ImuSample::default());
        h.put(2, d);
        let p = h.step::<Pose>(0);
        assert!(
            (p.p_fixed - Vector3::new(0.5, 1.0, 4.0)).norm() < 1e-12,
            "{p:?}"
        );
        assert!(p.valid);
        assert!(p.psi.abs() < 1e-12);
    }

    #[test]
    fn gyro_prediction_and_blend() {
        // first frame at level; then a roll rate of 0.5 rad/s for 10 releases (0.05 s):
        // Φ̂ = (−0.025, 0, 0) by the gyro; a new frame with φ_v = 0 blends to λ·(−0.025)
        let lev = view(
            0,
            Vector3::new(0.0, 0.0, 4.0),
            &q_ned(0.0, 0.0, 0.0),
            Vector3::zeros(),
            Gimbal::Fixed,
        );
        let mut h = Harness::new(&SPEC, &[("lambda", "0.8")], 200);
        h.put(0, ImuSample::default());
        h.put(2, lev);
        h.step::<Pose>(0);
        for _ in 0..10 {
            h.put(
                0,
                ImuSample {
                    gyro: Vector3::new(0.5, 0.0, 0.0),
                    accel: Vector3::zeros(),
                },
            );
            h.step::<Pose>(0);
        }
        h.put(0, ImuSample::default());
        h.put(2, lev);
        let p = h.step::<Pose>(0);
        // roll = −φ̂ = 0.8 * 0.025 = 0.02 rad
        let (roll, pitch, _) = p.q_fixed_body.euler_angles();
        let _ = pitch;
        let q_ned_est = dart_framework::msg::frames::r_fixed_ned().inverse();
        let q_ned_est = nalgebra::UnitQuaternion::from_rotation_matrix(&q_ned_est) * p.q_fixed_body;
        let (r, _, _) = q_ned_est.euler_angles();
        assert!((r - 0.02).abs() < 1e-12, "{r} ({roll})");
        // the position rotates with Φ̂: Q̂ = R_xyz(Φ̂) (0, 0, 4) seen level
        let phi = Vector3::new(-0.02, 0.0, 0.0);
        let want = pc::p_fixed_from_q_hat(&(pc::r_xyz(&phi) * Vector3::new(0.0, 0.0, 4.0)));
        assert!((p.p_fixed - want).norm() < 1e-12);
    }

    #[test]
    fn a_2dof_view_loses_the_offset_tilt() {
        // a 2-DOF view fed to FCF-CF: its vision attitude is the levelled camera's, so the
        // tilt of Q_cb is lost; with a zero offset it is exact again
        let e = worst_error(&SPEC, Gimbal::TwoDof, Vector3::new(0.2, 0.0, 0.1));
        assert!(e > 1e-3, "{e}");
        let e = worst_error(&SPEC, Gimbal::TwoDof, Vector3::zeros());
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn rejects_nan_and_times_out() {
        let good = view(
            0,
            Vector3::new(0.3, 1.0, 4.0),
            &q_ned(0.0, 0.0, 0.0),
            Vector3::zeros(),
            Gimbal::Fixed,
        );
        let mut h = Harness::new(&SPEC, &[("hold_timeout", "0.1")], 200);
        h.put(0, ImuSample::default());
        assert!(!h.step::<Pose>(0).valid, "no fix yet");
        h.put(2, good);
        let p0 = h.step::<Pose>(0);
        assert!(p0.valid);
        let mut bad = good;
        bad.markers[0].p_marker_cam.x = f64::NAN;
        h.put(2, bad);
        h.put(
            0,
            ImuSample {
                gyro: Vector3::new(f64::INFINITY, 0.0, 0.0),
                accel: Vector3::zeros(),
            },
        );
        let p1 = h.step::<Pose>(0);
        assert_eq!(p1.p_fixed, p0.p_fixed);
        assert!(p1.valid, "within hold_timeout");
        assert!(p1.q_fixed_body.coords.iter().all(|v| v.is_finite()));
        // 0.1 s = 20 releases at 200 Hz: still valid at 20, invalid after
        h.put(0, ImuSample::default());
        for _ in 0..19 {
            h.put(0, ImuSample::default());
            assert!(h.step::<Pose>(0).valid);
        }
        h.put(0, ImuSample::default());
        let p = h.step::<Pose>(0);
        assert!(!p.valid);
        assert_eq!(p.p_fixed, p0.p_fixed, "position held");
        // the marker reappears: valid again
        h.put(2, good);
        assert!(h.step::<Pose>(0).valid);
    }

    #[test]
    fn other_marker_ids_are_ignored() {
        let d = view(
            7,
            Vector3::new(0.3, 1.0, 4.0),
            &q_ned(0.0, 0.0, 0.0),
            Vector3::zeros(),
            Gimbal::Fixed,
        );
        let mut h = Harness::new(&SPEC, &[], 200);
        h.put(0, ImuSample::default());
        h.put(2, d);
        assert!(!h.step::<Pose>(0).valid);
        let mut h = Harness::new(&SPEC, &[("marker_id", "7")], 200);
        h.put(0, ImuSample::default());
        h.put(2, d);
        let p = h.step::<Pose>(0);
        assert!(p.valid && (p.p_fixed - Vector3::new(0.3, 1.0, 4.0)).norm() < 1e-12);
    }
}
