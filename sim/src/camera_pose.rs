//! `camera_pose`: a fixed camera pose for vision test graphs and demos: a camera at
//! `p_cam_fixed` (fixed frame, m) looking at `target` (m), rolled by `roll` (rad) about
//! its optical axis. Camera axes: z from the camera to the target, x = z × y_fixed
//! (horizontal, right of the view), y = z × x (down). A camera at (0, 0, d) looking at
//! the origin has `q_fixed_cam = diag(1, −1, −1)`.
//!
//! Output `pose`: `CameraPose` (`pose.p_cam_fixed.x`, `pose.q_fixed_cam.w`,
//! `pose.capture_tick` = the release tick, ...), every release. Parameters are validated (target distinct from the camera position and not
//! straight above or below it); no runtime failure modes.

use crate::scene::look_at;
use dart_framework::block::BuildContext;
use dart_framework::msg::CameraPose;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, Io, Out, ParamKind, ParamSpec, Params, RateSpec};

const POSE: Out<CameraPose> = Out::new(0, "pose", "Camera pose in the fixed frame");

pub const SPEC: BlockSpec = BlockSpec {
    kind: "camera_pose",
    doc: "A fixed camera pose (look-at) in the fixed frame, for vision graphs and demos.",
    inputs: &[],
    outputs: &[POSE.spec()],
    params: &[
        ParamSpec::new(
            "p_cam_fixed",
            ParamKind::Vec3 {
                min: -100.0,
                max: 100.0,
            },
            "m",
        )
        .default("(0.0, 0.0, 1.5)")
        .doc("camera position, fixed frame"),
        ParamSpec::new(
            "target",
            ParamKind::Vec3 {
                min: -100.0,
                max: 100.0,
            },
            "m",
        )
        .default("(0.0, 0.0, 0.0)")
        .doc("point looked at, fixed frame"),
        ParamSpec::new(
            "roll",
            ParamKind::Float {
                min: -3.2,
                max: 3.2,
            },
            "rad",
        )
        .default("0.0")
        .doc("roll about the optical axis"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 30,
    build,
    portable: true,
};

struct FixedPose(CameraPose);

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let pos = p.vec3("p_cam_fixed")?;
    let target = p.vec3("target")?;
    let d = target - pos;
    if d.norm() < 1e-6 || libm::hypot(d.x, d.z) < 1e-6 * d.norm() {
        return Err(ParamError::new(
            "target",
            "must differ from p_cam_fixed and not be straight above or below it",
        ));
    }
    Ok(Box::new(FixedPose(look_at(pos, target, p.f64("roll")?))))
}

impl Block for FixedPose {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        io.write(
            POSE,
            CameraPose {
                capture_tick: ctx.tick,
                ..self.0
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::testing::BlockHarness;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn facing_the_marker_is_the_flip() {
        let mut h = BlockHarness::new(&SPEC, &[("p_cam_fixed", "(0, 0, 4)")], 30).unwrap();
        h.step();
        let p = h.written::<CameraPose>(0).unwrap();
        let r = p.q_fixed_cam.to_rotation_matrix();
        let flip = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((r.matrix() - flip).norm() < 1e-12);
        assert_eq!(p.p_cam_fixed, Vector3::new(0.0, 0.0, 4.0));
        assert!(BlockHarness::new(&SPEC, &[("target", "(0, 5, 1.5)")], 30).is_err());
    }
}
