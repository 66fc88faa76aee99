//! `scf_mf_2dof`: Stabilised Camera Frame Madgwick Filter, 2-DOF gimbal (thesis 4.5.4,
//! DART-1.1).
//!
//! The camera is levelled in roll and pitch by its gimbal and turns with the drone's
//! heading; the offset Q_cb turns with the full attitude (4.19):
//!
//! `Q̂^f = R_z(ψ̂) Q^c + R_xyz(Φ̂) Q_cb`,
//!
//! Φ̂ from the Madgwick attitude (input `attitude`, as in FCF-MF), ψ̂ the heading
//! `frames::heading_fixed` of that attitude. **Thesis correction:** (4.20) prints R_z as a
//! rotation about the camera's z axis, which is the optical axis (horizontal): applied
//! literally it would roll the image. The heading turns the levelled camera about the
//! vertical, y_cam; following the mathematics R_z(ψ̂) is the ψ-only part of (4.9),
//! `R_xyz(0, 0, ψ̂) = [[cψ, 0, −sψ], [0, 1, 0], [sψ, 0, cψ]]`
//! ([`crate::position_common::r_heading_cam`]). A roll-pitch gimbal keeps its optical axis
//! in the vertical plane through the body's x axis, so the camera heading is exactly
//! `heading_fixed` (the heading of the body's nose), not the ψ of the (4.9) angles.
//! Q_cb is given in the body frame and expressed in the axes of a body-fixed camera
//! (`r_cam_body · q_cb`) before R_xyz(Φ̂). Output `p_fixed = (−Q̂_x, Q̂_y, Q̂_z)`.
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
    kind: "scf_mf_2dof",
    doc: "SCF-MF-2DOF position estimator (4.19-4.20): camera on a roll/pitch gimbal, \
          Q̂^f = R_z(ψ̂) Q^c + R_xyz(Φ̂) Q_cb (R_z about the vertical camera axis), fixed frame.",
    inputs: pc::INPUTS,
    outputs: pc::OUTPUTS,
    params: pc::PARAMS,
    rates: pc::RATES,
    default_rate: pc::DEFAULT_RATE,
    build,
    portable: true,
};

/// (4.19): `Q̂^f = R_z(ψ̂) Q^c + R_xyz(Φ̂) Q_cb`, R_z taken about the vertical (see above).
pub fn q_hat_f(i: &LawInput) -> Vector3<f64> {
    pc::r_heading_cam(i.psi_hat) * i.q_c + r_xyz(&i.phi_hat) * i.q_cb_cam
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    PositionEstimator::build(p, ctx, q_hat_f, AttitudeSource::Madgwick)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position_common::testkit::*;
    use nalgebra::Matrix3;

    #[test]
    fn recovers_the_position_with_a_2dof_gimbal() {
        let e = worst_error(&SPEC, Gimbal::TwoDof, q_cb_test());
        assert!(e < 1e-9, "{e}");
    }

    #[test]
    fn other_gimbal_modes_give_errors() {
        for g in [Gimbal::Fixed, Gimbal::ThreeDof] {
            let e = worst_error(&SPEC, g, q_cb_test());
            assert!(e > 0.1, "{g:?}: {e}");
        }
    }

    #[test]
    fn printed_4_20_is_wrong_for_a_turned_drone() {
        // (4.20) literally (about z_cam) vs the vertical-axis rotation, level drone turned
        // by ψ = 0.5 rad 4 m in front of the marker
        let psi: f64 = 0.5;
        let (s, c) = libm::sincos(psi);
        let r_z_printed = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        let q = q_ned(0.0, 0.0, -psi);
        let p = Vector3::new(0.0, 0.0, 4.0);
        let d = view(0, p, &q, Vector3::zeros(), Gimbal::TwoDof);
        let qc = d.markers[0].p_marker_cam;
        let ok = pc::p_fixed_from_q_hat(&(pc::r_heading_cam(psi) * qc));
        let bad = pc::p_fixed_from_q_hat(&(r_z_printed * qc));
        assert!((ok - p).norm() < 1e-12);
        assert!((bad - p).norm() > 1.0, "{bad:?}");
    }
}
