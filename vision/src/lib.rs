//! DART vision (thesis 4.1-4.4, chapter 5): fiducial detection with the AprilTag 3
//! library or OpenCV aruco, tag pose by IPPE on corners undistorted with the thesis's
//! camera model, and camera calibration fitting the thesis's k_ud. The rendered
//! camera of the simulator is in `dart-sim` (which uses this crate's tag bitmaps and
//! detector). OpenCV lives in this crate, so that the flight blocks and the framework
//! build without it.

use dart_framework::BlockSpec;

pub mod april;
pub mod calib;
pub mod detect;
pub mod detector;
pub mod display;
pub mod libm_abi;
pub mod tools;

/// What `marker_detector` (not portable: C libraries built per architecture) runs on,
/// for the log's platform record: the OpenCV version, the AprilTag library's file, and
/// how their math functions are computed ([`libm_abi::c_libm`]).
pub fn platform_libraries() -> Vec<(&'static str, String)> {
    vec![
        (
            "opencv",
            opencv::core::get_version_string().unwrap_or_else(|e| format!("unknown ({e})")),
        ),
        ("apriltag", april::library_file()),
        ("c_libm", libm_abi::c_libm()),
    ]
}

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![detector::SPEC]
}
