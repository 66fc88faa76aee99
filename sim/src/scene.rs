//! Helpers shared by the tests, benches and tools: look-at camera poses and rendered
//! frames of one tag at a known pose.

use crate::camera_render::{Renderer, Scene, WorldTag, tag_in_camera};
use dart_blocks::camera_model::CameraModel;
use dart_framework::msg::{CameraPose, GrayFrame};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A camera at `p` (fixed frame) looking at `target`, rolled by `roll` about its axis.
pub fn look_at(p: Vector3<f64>, target: Vector3<f64>, roll: f64) -> CameraPose {
    let z = (target - p).normalize();
    let x = z.cross(&Vector3::y()).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let q = UnitQuaternion::from_rotation_matrix(&r)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    CameraPose {
        p_cam_fixed: p,
        q_fixed_cam: q,
        capture_tick: 0,
    }
}

/// Renders one tag and returns the frame and the true corners (px, DART order) and
/// the true pose (p_marker_cam, q_cam_marker).
pub fn render_tag(
    camera: CameraModel,
    tag: WorldTag,
    pose: &CameraPose,
    noise: f32,
    seed: u64,
) -> (
    Box<GrayFrame>,
    [Vector2<f64>; 4],
    Vector3<f64>,
    UnitQuaternion<f64>,
) {
    let mut scene = Scene::new(camera, "apriltag_36h11", &[tag]).expect("scene");
    scene.noise = noise;
    let mut r = Renderer::new(scene);
    let mut frame = Box::<GrayFrame>::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    r.render(pose, &mut rng, &mut frame);
    let (q, t) = tag_in_camera(&tag, pose);
    let corners = Scene::tag_corners(tag.size).map(|c| {
        camera
            .project(&(q * c + t))
            .unwrap_or_else(|| Vector2::new(f64::NAN, f64::NAN))
    });
    (frame, corners, t, q)
}
