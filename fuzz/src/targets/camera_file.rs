//! The camera-file reader of `dart detect --camera` and `dart vision-fit --camera`
//! (vision/src/tools.rs `parse_camera_file`), then what `dart detect` does with the
//! model: undistort a tag's corners and solve its pose (OpenCV `solvePnP`).
//!
//! Input: the text of a camera file. Seeds: files written by `tools::camera_file`.
//! Properties: no panic, no native crash; a validated model projects finite points
//! to finite pixels or refuses them.

use dart_vision::detect::PoseSolver;
use dart_vision::tools::parse_camera_file;
use nalgebra::{Vector2, Vector3};

pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cam) = parse_camera_file("fuzz.ron", text) else {
        return;
    };
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    for px in [
        Vector2::new(cam.u0, cam.v0),
        Vector2::new(0.0, 0.0),
        Vector2::new(w - 1.0, h - 1.0),
        Vector2::new(w / 3.0, h * 0.7),
    ] {
        if let Some(r) = cam.pixel_to_ray(&px) {
            assert!(r.iter().all(|v| v.is_finite()), "{cam:?}: {px:?} -> {r:?}");
        }
        let _ = cam.contains(&px);
    }
    // a 0.2 m tag 1.5 m in front of the camera, slightly off axis
    let mut corners = [[0.0; 2]; 4];
    let mut all = true;
    for (c, (x, y)) in corners
        .iter_mut()
        .zip([(-0.1, 0.1), (0.1, 0.1), (0.1, -0.1), (-0.1, -0.1)])
    {
        match cam.project(&Vector3::new(x + 0.05, y - 0.03, 1.5)) {
            Some(px) => {
                assert!(px.iter().all(|v| v.is_finite()), "{cam:?} -> {px:?}");
                *c = [px.x, px.y];
            }
            None => all = false,
        }
    }
    if all {
        let mut solver = PoseSolver::new().expect("OpenCV buffers");
        let _ = solver.solve(&cam, &corners, 0.2);
    }
}
