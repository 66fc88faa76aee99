//! `scf_mf_3dof`: Stabilised Camera Frame Madgwick Filter, 3-DOF gimbal (thesis 4.5.5,
//! DART-1.2).
//!
//! The gimbal holds the camera fixed in the world, level and looking at the marker along
//! −z_fixed, so its axes are the thesis axes t and Q^c needs no rotation (4.21):
//!
//! `Q̂^f = Q^c + R_xyz(Φ̂) Q_cb`,
//!
//! Φ̂ from the Madgwick attitude (input `attitude`), Q_cb (body FRD) expressed in the axes
//! of a body-fixed camera (`r_cam_body · q_cb`). Output `p_fixed = (−Q̂_x, Q̂_y, Q̂_z)`,
//! heading from the attitude. The camera's heading must be the marker direction (the
//! gimbal's yaw reference); a misaligned yaw reference is not estimated.
//!
//! Ports (identical for the four estimators): in `imu` (unused here), `attitude`
//! (`required: false` for identical ports, but needed: `valid = false` until it arrives),
//! `markers`; out `pose`. Parameters: `marker_id`, `q_cb` (m, body FRD), `lambda`
//! (ignored), `hold_timeout` (s). Frames, timing and safe behaviour:
//! [`crate::position_common`].

use crate::position_common::{self as pc, AttitudeSource, LawInput, PositionEstimator, r_xyz};
use dart_framework::block::BuildContext;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Params};
use nalgebra::Vector3;

pub const SPEC: BlockSpec = BlockSpec {
    kind: "scf_mf_3dof",
    doc: "SCF-MF-3DOF position estimator (4.21): camera fully stabilised by a 3-DOF gimbal, \
          Q̂^f = Q^c + R_xyz(Φ̂) Q_cb, mapped to the fixed frame (centre of thrust).",
    inputs: pc::INPUTS,
    outputs: pc::OUTPUTS,
    params: pc::PARAMS,
    rates: pc::RATES,
    default_rate: pc::DEFAULT_RATE,
    build,
    portable: true,
};

/// (4.21): `Q̂^f = Q^c + R_xyz(Φ̂) Q_cb`.
pub fn q_hat_f(i: &LawInput) -> Vector3<f64> {
    i.q_c + r_xyz(&i.phi_hat) * i.q_cb_cam
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    PositionEstimator::build(p, ctx, q_hat_f, AttitudeSource::Madgwick)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position_common::testkit::*;

    #[test]
    fn recovers_the_position_with_a_3dof_gimbal() {
        let e = worst_error(&SPEC, Gimbal::ThreeDof, q_cb_test());
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn other_gimbal_modes_give_errors() {
        for g in [Gimbal::Fixed, Gimbal::TwoDof] {
            let e = worst_error(&SPEC, g, q_cb_test());
            assert!(e > 0.1, "{g:?}: {e}");
        }
    }

    #[test]
    fn the_offset_matters() {
        // ignoring Q_cb (param zero) while the camera is offset: error = |Q_cb| exactly
        let q = q_ned(0.2, -0.1, 0.3);
        let p = Vector3::new(0.4, 1.0, 3.0);
        let d = view(0, p, &q, q_cb_test(), Gimbal::ThreeDof);
        let mut h = Harness::new(&SPEC, &[], 200);
        h.put(0, dart_framework::msg::ImuSample::default());
        h.put(1, dart_framework::msg::Attitude { q });
        h.put(2, d);
        let out = h.step::<dart_framework::msg::Pose>(0);
        assert!(((out.p_fixed - p).norm() - q_cb_test().norm()).abs() < 1e-12);
    }
}
