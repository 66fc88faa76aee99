//! `fcf_mf`: Fixed Camera Frame Madgwick Filter (thesis 4.5.3, DART-1.0).
//!
//! As FCF-CF (4.8) but the attitude Φ̂ comes from the Madgwick filter (input `attitude`,
//! q_ned_body, 4.11-4.18) instead of the vision attitude:
//!
//! `Q̂^f = R_xyz(Φ̂) [Q^c + Q_cb]`, Φ̂ = the (4.9) angles of the body-fixed camera,
//! `R_xyz(Φ̂) = R_t_fixed · R_fixed_ned · R_ned_body · R_body_cam` (NED North = the
//! initial heading, facing the marker; `frames::r_fixed_ned`).
//!
//! The equation is [`crate::fcf_cf::q_hat_f`]; `p_fixed = (−Q̂_x, Q̂_y, Q̂_z)`; heading
//! `psi = frames::heading_fixed(q_fixed_body_from_ned(q))`.
//!
//! Ports (identical for the four estimators): in `imu` (ImuSample, required, unused here),
//! `attitude` (Attitude, `required: false` so the ports match FCF-CF, but needed: the
//! pose stays `valid = false` until an attitude arrives), `markers` (MarkerDetections,
//! required); out `pose` (Pose). Parameters: `marker_id`, `q_cb` (m, body FRD), `lambda`
//! (ignored), `hold_timeout` (s). Frames, timing (no latency compensation) and safe
//! behaviour: see [`crate::position_common`].

use crate::position_common::{self as pc, AttitudeSource, PositionEstimator};
use dart_framework::block::BuildContext;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Params};

pub const SPEC: BlockSpec = BlockSpec {
    kind: "fcf_mf",
    doc: "FCF-MF position estimator (4.5.3): Madgwick attitude Φ̂, Q̂^f = R_xyz(Φ̂)(Q^c + Q_cb) \
          for a body-fixed camera, mapped to the fixed frame (centre of thrust).",
    inputs: pc::INPUTS,
    outputs: pc::OUTPUTS,
    params: pc::PARAMS,
    rates: pc::RATES,
    default_rate: pc::DEFAULT_RATE,
    build,
    portable: true,
};

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    PositionEstimator::build(p, ctx, crate::fcf_cf::q_hat_f, AttitudeSource::Madgwick)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position_common::testkit::*;
    use dart_framework::msg::frames::heading_fixed;
    use dart_framework::msg::{Attitude, ImuSample, Pose};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn recovers_the_position_with_a_fixed_camera() {
        let e = worst_error(&SPEC, Gimbal::Fixed, q_cb_test());
        assert!(e < 1e-9, "{e}");
        let e = worst_error(&SPEC, Gimbal::Fixed, Vector3::zeros());
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn a_stabilised_camera_breaks_it() {
        // FCF-MF rotates Q^c by the full attitude: wrong when the gimbal already levelled it
        for g in [Gimbal::TwoDof, Gimbal::ThreeDof] {
            let e = worst_error(&SPEC, g, q_cb_test());
            assert!(e > 0.1, "{g:?}: {e}");
        }
    }

    #[test]
    fn heading_is_the_attitude_heading() {
        let q = q_ned(0.1, -0.2, 0.3);
        let p = estimate(
            &SPEC,
            Gimbal::Fixed,
            Vector3::new(0.0, 1.0, 3.0),
            &q,
            Vector3::zeros(),
        );
        let want = heading_fixed(&dart_framework::msg::frames::q_fixed_body_from_ned(&q));
        assert!((p.psi - want).abs() < 1e-12);
        assert!((p.psi + 0.3).abs() < 0.1, "yaw right is a negative ψ_fixed");
    }

    #[test]
    fn invalid_until_an_attitude_arrives_and_rejects_nan() {
        let q = q_ned(0.0, 0.0, 0.0);
        let d = view(
            0,
            Vector3::new(0.0, 1.0, 3.0),
            &q,
            Vector3::zeros(),
            Gimbal::Fixed,
        );
        let mut h = Harness::new(&SPEC, &[], 200);
        h.put(0, ImuSample::default());
        h.put(2, d);
        assert!(!h.step::<Pose>(0).valid);
        let nan = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
        h.put(1, Attitude { q: nan });
        h.put(2, d);
        assert!(!h.step::<Pose>(0).valid, "NaN attitude rejected");
        h.put(1, Attitude { q });
        h.put(2, d);
        let p = h.step::<Pose>(0);
        assert!(p.valid && (p.p_fixed - Vector3::new(0.0, 1.0, 3.0)).norm() < 1e-12);
    }
}
