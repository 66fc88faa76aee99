//! Helpers of the `dart detect` and `dart calibrate` commands (image files, camera
//! files). Impure (file I/O): tools only, never called from a block.

use crate::calib::{Board, Calibration, calibrate};
use crate::detect::{DetectorConfig, PoseSolver, TagDetector};
use dart_blocks::camera_model::CameraModel;
use nalgebra::{UnitQuaternion, Vector3};
use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;

fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

/// Reads an image file (any format imgcodecs knows) as grey: (width, height, pixels).
pub fn load_gray(path: &str) -> Result<(usize, usize, Vec<u8>), String> {
    let m = load_gray_mat(path)?;
    let m = if m.is_continuous() {
        m
    } else {
        cv(m.try_clone())?
    };
    Ok((
        m.cols() as usize,
        m.rows() as usize,
        cv(m.data_bytes())?.to_vec(),
    ))
}

fn load_gray_mat(path: &str) -> Result<Mat, String> {
    // imread opens FIFOs and devices too, and blocks on a FIFO without writer
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Err(format!("{path}: not a regular file, so not an image")),
        Err(e) => return Err(format!("{path}: {e}")),
    }
    let m = cv(imgcodecs::imread(path, imgcodecs::IMREAD_GRAYSCALE))?;
    if m.empty() {
        return Err(format!("{path}: cannot read the image"));
    }
    Ok(m)
}

/// Writes grey pixels to an image file (format from the extension).
pub fn save_gray(path: &str, width: usize, height: usize, pixels: &[u8]) -> Result<(), String> {
    let m = cv(Mat::new_rows_cols_with_data(
        height as i32,
        width as i32,
        pixels,
    ))?;
    if !cv(imgcodecs::imwrite_def(path, &m))? {
        return Err(format!("{path}: cannot write the image"));
    }
    Ok(())
}

/// One detection of [`detect_image`].
#[derive(Clone, Debug)]
pub struct FoundTag {
    pub id: u32,
    /// DART order, px, (0, 0) = centre of the top-left pixel.
    pub corners: [[f64; 2]; 4],
    /// (p_marker_cam, q_cam_marker) when a camera was given.
    pub pose: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
}

/// Detects the tags of one image file.
pub fn detect_image(
    path: &str,
    cfg: &DetectorConfig,
    camera: Option<&CameraModel>,
    tag_size: f64,
) -> Result<Vec<FoundTag>, String> {
    let (w, h, px) = load_gray(path)?;
    if let Some(c) = camera
        && (c.width as usize, c.height as usize) != (w, h)
    {
        return Err(format!(
            "{path}: the image is {w}x{h} px, the camera file describes a {}x{} px camera",
            c.width, c.height
        ));
    }
    let mut det = TagDetector::new(cfg, w, h).map_err(|e| format!("{path}: {e}"))?;
    let mut raw = vec![];
    det.detect(&px, |t| raw.push(*t))
        .map_err(|e| format!("{path}: {e}"))?;
    let mut solver = PoseSolver::new()?;
    Ok(raw
        .into_iter()
        .map(|t| FoundTag {
            id: t.id,
            corners: t.corners,
            pose: camera.and_then(|c| solver.solve(c, &t.corners, tag_size)),
        })
        .collect())
}

/// Most images [`calibrate_dir`] uses (a calibration needs 5 to 50).
pub const MAX_CALIBRATION_IMAGES: usize = 500;
/// Most pixels of all images of [`calibrate_dir`] together (1 Gpx of grey in memory).
pub const MAX_CALIBRATION_PIXELS: usize = 1 << 30;

/// Calibrates from the image files of a directory (sorted by name).
pub fn calibrate_dir(dir: &str, board: &Board) -> Result<(Vec<String>, Calibration), String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| format!("{dir}: {e}"))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg", "pgm", "bmp", "tif", "tiff"]
                    .contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(format!(
            "{dir}: no image files (png, jpg, jpeg, pgm, bmp, tif, tiff)"
        ));
    }
    if names.len() > MAX_CALIBRATION_IMAGES {
        return Err(format!(
            "{dir}: {} images, at most {MAX_CALIBRATION_IMAGES} are used for a calibration",
            names.len()
        ));
    }
    let mut pixels = 0usize;
    let mut images = Vec::with_capacity(names.len());
    for n in &names {
        let m = load_gray_mat(n)?;
        pixels = pixels.saturating_add(m.total());
        if pixels > MAX_CALIBRATION_PIXELS {
            return Err(format!(
                "{dir}: the images hold more than {} Mpx together (at {n}), the most a \
                 calibration loads",
                MAX_CALIBRATION_PIXELS >> 20
            ));
        }
        images.push(m);
    }
    let c = calibrate(&images, board)?;
    Ok((names, c))
}

/// The camera file text: the `CameraModel` in RON, OpenCV's model in comments.
pub fn camera_file(c: &Calibration) -> String {
    let m = &c.camera;
    format!(
        "// DART camera model (thesis 4.2-4.4), fitted by `dart calibrate`.\n\
         // reprojection RMS: thesis model {:.4} px, OpenCV model {:.4} px\n\
         // OpenCV: fx {:.4} fy {:.4} cx {:.4} cy {:.4}, dist (k1 k2 p1 p2 k3) {:?}\n\
         (\n    u0: {:?},\n    v0: {:?},\n    rho_x: {:?},\n    rho_y: {:?},\n    k_ud: {:?},\n    \
         width: {},\n    height: {},\n)\n",
        c.rms_thesis,
        c.rms_opencv,
        c.opencv_k[0],
        c.opencv_k[1],
        c.opencv_k[2],
        c.opencv_k[3],
        c.opencv_dist,
        m.u0,
        m.v0,
        m.rho_x,
        m.rho_y,
        m.k_ud,
        m.width,
        m.height
    )
}

/// Most bytes a camera file may have: [`camera_file`] writes a few hundred.
pub const MAX_CAMERA_FILE: u64 = 64 * 1024;

/// Parses the text of a camera file (RON `CameraModel`, as [`camera_file`] writes it)
/// and validates the model; errors start with `name`.
pub fn parse_camera_file(name: &str, text: &str) -> Result<CameraModel, String> {
    let c: CameraModel = ron::from_str(text).map_err(|e| format!("{name}:{e}"))?;
    c.validate().map_err(|e| format!("{name}: {e}"))?;
    Ok(c)
}

/// Reads a camera file (`--camera FILE`): at most [`MAX_CAMERA_FILE`] bytes, then
/// [`parse_camera_file`].
pub fn read_camera_file(path: &str) -> Result<CameraModel, String> {
    let bytes = dart_framework::files::read_bounded(
        std::path::Path::new(path),
        MAX_CAMERA_FILE,
        "a camera file",
    )
    .map_err(|e| format!("{path}: {e}"))?;
    let text = String::from_utf8(bytes).map_err(|e| format!("{path}: {e}"))?;
    parse_camera_file(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calibration(camera: CameraModel) -> Calibration {
        Calibration {
            camera,
            opencv_k: [camera.rho_x, camera.rho_y, camera.u0, camera.v0],
            opencv_dist: vec![0.1, -0.02, 0.0, 0.0, 0.001],
            rms_opencv: 0.2,
            rms_thesis: 0.3,
            found: vec![true],
        }
    }

    #[test]
    fn camera_file_reads_back_bit_for_bit() {
        let c = CameraModel {
            u0: 321.123456789,
            v0: 239.9,
            rho_x: 612.25,
            rho_y: 1.0 / 3.0 * 1800.0,
            k_ud: -0.1234567890123,
            width: 640,
            height: 480,
        };
        let text = camera_file(&calibration(c));
        assert_eq!(parse_camera_file("cam.ron", &text), Ok(c));
    }

    #[test]
    fn a_bad_camera_file_names_itself() {
        let c = CameraModel {
            rho_x: -1.0,
            ..CameraModel::default()
        };
        let e = parse_camera_file("cam.ron", &camera_file(&calibration(c))).unwrap_err();
        assert_eq!(e, "cam.ron: rho_x and rho_y must be positive");
        let e = parse_camera_file("cam.ron", "(u0: 1.0)").unwrap_err();
        assert!(e.starts_with("cam.ron:1:"), "{e}");
    }

    #[test]
    fn camera_file_reads_are_bounded() {
        // an endless file is cut after the limit, not read into memory
        let e = read_camera_file("/dev/zero").unwrap_err();
        assert_eq!(
            e,
            format!(
                "/dev/zero: larger than {MAX_CAMERA_FILE} bytes, the most a camera file may have"
            )
        );
        let e = read_camera_file("/nonexistent/cam.ron").unwrap_err();
        assert!(e.starts_with("/nonexistent/cam.ron: "), "{e}");
    }
}
