//! DART vision (thesis 4.1-4.4, chapter 5): fiducial detection with the AprilTag 3
//! library or OpenCV aruco, tag pose by IPPE on corners undistorted with the thesis's
//! camera model, camera calibration fitting the thesis's k_ud, and a rendered camera
//! for the simulator. OpenCV lives in this crate only, so that the other crates build
//! without it.

use dart_framework::BlockSpec;

pub mod april;
pub mod calib;
pub mod camera_pose;
pub mod detect;
pub mod detector;
pub mod display;
pub mod noise_fit;
pub mod render;
pub mod testutil;
pub mod tools;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![detector::SPEC, render::SPEC, camera_pose::SPEC]
}
