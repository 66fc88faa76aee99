//! Tag detection and pose, the library behind the `marker_detector` block and
//! `dart detect`: two backends (AprilTag 3 library, OpenCV 4.6 aruco of chapter 5) and
//! the pose by `solvePnP` (IPPE_SQUARE) on corners undistorted with the thesis's model.
//!
//! # Corners
//! Every backend returns corners in the DART order: top-left, top-right, bottom-right,
//! bottom-left of the upright tag (the official tag image, as `apriltag_to_image` draws
//! it) seen from the front, in pixels with (0, 0) the centre of the top-left pixel, u
//! right, v down. OpenCV's DICT_APRILTAG_36h11 bitmap is the official one turned by 180°,
//! so its corner 0 is the official bottom-right: we rotate its list by two.
//!
//! # Pose (4.1-4.4)
//! The thesis's model maps a *distorted* pixel to *undistorted* normalised coordinates,
//! `n = d (1 + k_ud |d|²)` (4.2-4.4), the inverse direction of OpenCV's forward
//! distortion model, so it cannot be handed to OpenCV as distortion coefficients. We
//! undistort the four corners with `CameraModel::pixel_to_normalised` and solve
//! `solvePnP(IPPE_SQUARE)` with the identity camera matrix and no distortion on the
//! normalised points. Object points (tag frame: x right, y up, z out of the face, as
//! the marker frame of `frames`): (−s/2, s/2, 0), (s/2, s/2, 0), (s/2, −s/2, 0),
//! (−s/2, −s/2, 0), the order IPPE_SQUARE requires. The result `(rvec, tvec)` maps tag
//! coordinates into the camera frame: `p_marker_cam = tvec` (Q^c of (4.1)) and
//! `q_cam_marker = exp(rvec)`.

use crate::april::{AprilDetector, AprilParams, RawTag};
use dart_blocks::camera_model::CameraModel;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use opencv::core::{Mat, Point2d, Point2f, Point3d, Ptr, Vector};
use opencv::prelude::*;
use opencv::{aruco, calib3d};

/// Detector backends.
pub const BACKENDS: &[&str] = &["apriltag", "opencv"];
/// Corner refinements of the OpenCV backend; `auto` is [`default_refine`] of the
/// dictionary.
pub const REFINES: &[&str] = &["auto", "none", "subpix", "contour", "apriltag"];

/// The OpenCV backend's corner refinement for a dictionary, from measurements on real
/// photographs (docs/vision.md, "Real photographs"; `tests/vision_photos.rs`):
/// * ArUco dictionaries: `apriltag` (CORNER_REFINE_APRILTAG). On four photographs of a
///   printed ChArUco board (DICT_6X6_250, markers of 20-30 px), against the marker
///   corners given by the board's chessboard corners, the median corner error is
///   0.39 px, against 0.84 px with `contour`, 0.94 px with `none` and 1.41 px with
///   `subpix`, and it finds as many markers (68 against 67).
/// * AprilTag dictionaries: `contour`. On the AprilTag library's three photographs
///   (47 small tag36h11 tags), `apriltag` refinement matches the library's published
///   corners best but finds 15 tags, `contour` finds 20 (as `none` and `subpix`) with
///   0.90 px median error, against 1.30 px (`none`) and 2.37 px (`subpix`).
pub fn default_refine(dict: &str) -> &'static str {
    if dict.starts_with("aruco_") {
        "apriltag"
    } else {
        "contour"
    }
}
/// Dictionaries by name (the OpenCV backend knows all, the AprilTag one the apriltag_*).
pub const DICTS: &[&str] = &[
    "apriltag_36h11",
    "apriltag_25h9",
    "apriltag_16h5",
    "aruco_original",
    "aruco_4x4_50",
    "aruco_5x5_100",
    "aruco_6x6_250",
];

/// Settings of a detector.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectorConfig {
    pub backend: String,
    pub dict: String,
    /// OpenCV corner refinement: auto ([`default_refine`]), none, subpix, contour,
    /// apriltag.
    pub refine: String,
    pub april: AprilParams,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            backend: "apriltag".into(),
            dict: "apriltag_36h11".into(),
            refine: "auto".into(),
            april: AprilParams::default(),
        }
    }
}

struct OpenCvDetector {
    dict: Ptr<aruco::Dictionary>,
    params: Ptr<aruco::DetectorParameters>,
    image: Mat,
    corners: Vector<Vector<Point2f>>,
    ids: Vector<i32>,
    rejected: Vector<Vector<Point2f>>,
    /// Corner list rotation to the DART order.
    rotate: usize,
    /// Added to both coordinates of every corner (pixel convention of the refiner).
    shift: f64,
}

enum Backend {
    April(AprilDetector),
    OpenCv(Box<OpenCvDetector>),
}

/// A tag detector for `width x height` grey images.
pub struct TagDetector {
    backend: Backend,
    width: usize,
    height: usize,
}

fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

fn opencv_dict(name: &str) -> Option<(i32, usize)> {
    // (dictionary, rotation of its corner list to the DART order)
    Some(match name {
        "apriltag_36h11" => (aruco::DICT_APRILTAG_36h11, 2),
        "apriltag_25h9" => (aruco::DICT_APRILTAG_25h9, 2),
        "apriltag_16h5" => (aruco::DICT_APRILTAG_16h5, 2),
        "aruco_original" => (aruco::DICT_ARUCO_ORIGINAL, 0),
        "aruco_4x4_50" => (aruco::DICT_4X4_50, 0),
        "aruco_5x5_100" => (aruco::DICT_5X5_100, 0),
        "aruco_6x6_250" => (aruco::DICT_6X6_250, 0),
        _ => return None,
    })
}

impl TagDetector {
    pub fn new(cfg: &DetectorConfig, width: usize, height: usize) -> Result<Self, String> {
        if width == 0 || height == 0 {
            return Err("empty image".into());
        }
        // the C libraries' math through the libm crate (libm_abi)
        crate::libm_abi::linked();
        use crate::april::{MAX_PIXELS, MAX_SIDE};
        if width > MAX_SIDE || height > MAX_SIDE || width.saturating_mul(height) > MAX_PIXELS {
            return Err(format!(
                "image of {width}x{height} px: the detector takes at most {MAX_SIDE} px per \
                 side and {} Mpx",
                MAX_PIXELS >> 20
            ));
        }
        let backend = match cfg.backend.as_str() {
            "apriltag" => Backend::April(AprilDetector::new(&cfg.dict, &cfg.april, width, height)?),
            "opencv" => {
                cv(opencv::core::set_num_threads(1))?;
                let (d, rotate) = opencv_dict(&cfg.dict)
                    .ok_or_else(|| format!("unknown dictionary {}", cfg.dict))?;
                let dict = cv(aruco::get_predefined_dictionary_i32(d))?;
                let mut params = cv(aruco::DetectorParameters::create())?;
                let refine = match cfg.refine.as_str() {
                    "auto" => default_refine(&cfg.dict),
                    r => r,
                };
                let m = match refine {
                    "none" => aruco::CORNER_REFINE_NONE,
                    "subpix" => aruco::CORNER_REFINE_SUBPIX,
                    "contour" => aruco::CORNER_REFINE_CONTOUR,
                    "apriltag" => aruco::CORNER_REFINE_APRILTAG,
                    r => return Err(format!("unknown corner refinement {r}")),
                };
                params.set_corner_refinement_method(m);
                let image = cv(Mat::new_rows_cols_with_default(
                    height as i32,
                    width as i32,
                    opencv::core::CV_8UC1,
                    opencv::core::Scalar::all(0.0),
                ))?;
                Backend::OpenCv(Box::new(OpenCvDetector {
                    dict,
                    params,
                    image,
                    corners: Vector::new(),
                    ids: Vector::new(),
                    rejected: Vector::new(),
                    rotate,
                    // OpenCV's CORNER_REFINE_APRILTAG runs the AprilTag code, whose
                    // pixel (0, 0) is the top-left corner of the first pixel (april.rs)
                    shift: if m == aruco::CORNER_REFINE_APRILTAG {
                        -0.5
                    } else {
                        0.0
                    },
                }))
            }
            b => return Err(format!("unknown backend {b}")),
        };
        Ok(Self {
            backend,
            width,
            height,
        })
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Detects the tags of a row-major `width x height` image, calling `f` for each
    /// (DART corner order). Returns the number of tags, or an error (wrong size, OpenCV).
    pub fn detect(&mut self, pixels: &[u8], mut f: impl FnMut(&RawTag)) -> Result<usize, String> {
        let n = self.width * self.height;
        let Some(src) = pixels.get(..n) else {
            return Err("image smaller than width x height".into());
        };
        match &mut self.backend {
            Backend::April(a) => a.detect(src, f).ok_or_else(|| "wrong image size".into()),
            Backend::OpenCv(o) => {
                cv(o.image.data_bytes_mut())?.copy_from_slice(src);
                cv(aruco::detect_markers(
                    &o.image,
                    &o.dict,
                    &mut o.corners,
                    &mut o.ids,
                    &o.params,
                    &mut o.rejected,
                ))?;
                let mut count = 0;
                for (id, c) in o.ids.iter().zip(o.corners.iter()) {
                    if id < 0 || c.len() != 4 {
                        continue;
                    }
                    let mut t = RawTag {
                        id: id as u32,
                        ..RawTag::default()
                    };
                    for (i, slot) in t.corners.iter_mut().enumerate() {
                        let p = c.get((i + o.rotate) % 4).unwrap_or_default();
                        *slot = [f64::from(p.x) + o.shift, f64::from(p.y) + o.shift];
                    }
                    f(&t);
                    count += 1;
                }
                Ok(count)
            }
        }
    }
}

/// `solvePnP(IPPE_SQUARE)` on corners undistorted with the thesis's model, with its
/// OpenCV buffers preallocated.
pub struct PoseSolver {
    obj: Vector<Point3d>,
    img: Vector<Point2d>,
    k: Mat,
    dist: Mat,
    rvec: Mat,
    tvec: Mat,
}

impl PoseSolver {
    pub fn new() -> Result<Self, String> {
        crate::libm_abi::linked();
        let mut obj = Vector::with_capacity(4);
        let mut img = Vector::with_capacity(4);
        for _ in 0..4 {
            obj.push(Point3d::default());
            img.push(Point2d::default());
        }
        Ok(Self {
            obj,
            img,
            k: cv(Mat::eye(3, 3, opencv::core::CV_64F).and_then(|m| m.to_mat()))?,
            dist: Mat::default(),
            rvec: cv(Mat::zeros(3, 1, opencv::core::CV_64F).and_then(|m| m.to_mat()))?,
            tvec: cv(Mat::zeros(3, 1, opencv::core::CV_64F).and_then(|m| m.to_mat()))?,
        })
    }

    /// Pose of a square tag of edge `size` (m) from its corners (px, DART order):
    /// (p_marker_cam, q_cam_marker). None when a corner cannot be undistorted or the
    /// solver fails.
    pub fn solve(
        &mut self,
        camera: &CameraModel,
        corners: &[[f64; 2]; 4],
        size: f64,
    ) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
        let h = size / 2.0;
        let obj = [(-h, h), (h, h), (h, -h), (-h, -h)];
        for (i, (c, o)) in corners.iter().zip(obj).enumerate() {
            let n = camera.pixel_to_normalised(&Vector2::new(c[0], c[1]))?;
            self.img.set(i, Point2d::new(n.x, n.y)).ok()?;
            self.obj.set(i, Point3d::new(o.0, o.1, 0.0)).ok()?;
        }
        self.run()
    }

    fn run(&mut self) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
        let ok = calib3d::solve_pnp(
            &self.obj,
            &self.img,
            &self.k,
            &self.dist,
            &mut self.rvec,
            &mut self.tvec,
            false,
            calib3d::SOLVEPNP_IPPE_SQUARE,
        )
        .ok()?;
        if !ok {
            return None;
        }
        let r = mat3(&self.rvec)?;
        let t = mat3(&self.tvec)?;
        let all = r.iter().chain(t.iter()).all(|v| v.is_finite());
        (all && t.z > 0.0).then(|| (t, UnitQuaternion::from_scaled_axis(r)))
    }
}

fn mat3(m: &Mat) -> Option<Vector3<f64>> {
    Some(Vector3::new(
        *m.at::<f64>(0).ok()?,
        *m.at::<f64>(1).ok()?,
        *m.at::<f64>(2).ok()?,
    ))
}

/// Bilinear sample of a row-major grey image at (x, y) px (pixel centres at integers).
fn bilinear(px: &[u8], w: usize, h: usize, x: f64, y: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0 && x < (w - 1) as f64 && y < (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let g = |u: usize, v: usize| px.get(v * w + u).map(|p| f64::from(*p));
    let top = g(x0, y0)? * (1.0 - fx) + g(x0 + 1, y0)? * fx;
    let bot = g(x0, y0 + 1)? * (1.0 - fx) + g(x0 + 1, y0 + 1)? * fx;
    Some(top * (1.0 - fy) + bot * fy)
}

/// Number of edge samples of [`refine_corners`].
const EDGE_SAMPLES: usize = 24;

/// Edge refinement under the thesis's distortion: the tag's edges are straight in the
/// *undistorted* normalised image, not in the pixel image (4.2-4.4 bend them), so
/// fitting straight lines in pixels (as the libraries do) biases the corners. For each
/// edge between two detected corners we sample `EDGE_SAMPLES` points of the chord (away
/// from the corners), locate the dark-to-light edge along the chord's outward normal as
/// the gradient-weighted centroid of the intensity profile (window ±0.4 cell, ≤ 3 px,
/// quarter-pixel steps, bilinear), undistort those edge points with
/// `pixel_to_normalised`, fit a line to them by total least squares, and intersect
/// adjacent lines. Returns the four corners in normalised coordinates (DART order), or
/// None when an edge has too few points or the lines are degenerate. Allocation-free.
pub fn refine_corners(
    px: &[u8],
    w: usize,
    h: usize,
    camera: &CameraModel,
    corners: &[[f64; 2]; 4],
) -> Option<[Vector2<f64>; 4]> {
    let c: [Vector2<f64>; 4] = corners.map(|p| Vector2::new(p[0], p[1]));
    let centre = (c[0] + c[1] + c[2] + c[3]) / 4.0;
    let side = (0..4).map(|i| (c[(i + 1) % 4] - c[i]).norm()).sum::<f64>() / 4.0;
    let half = (0.4 * side / 8.0).min(3.0);
    if half < 0.75 {
        return None;
    }
    let steps = (half / 0.25) as i32;
    // lines as (point, direction) in normalised coordinates
    let mut lines = [(Vector2::zeros(), Vector2::zeros()); 4];
    for (i, line) in lines.iter_mut().enumerate() {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        let dir = (b - a).normalize();
        let mut n = Vector2::new(-dir.y, dir.x);
        if n.dot(&(a - centre)) < 0.0 {
            n = -n; // outward: from the black border to the white ring
        }
        let mut pts = [Vector2::zeros(); EDGE_SAMPLES];
        let mut k = 0;
        for j in 0..EDGE_SAMPLES {
            let t = 0.12 + 0.76 * j as f64 / (EDGE_SAMPLES - 1) as f64;
            let p = a + (b - a) * t;
            let (mut sw, mut sws) = (0.0, 0.0);
            let mut prev = None;
            for s in -steps..=steps {
                let q = p + n * (f64::from(s) * 0.25);
                let Some(v) = bilinear(px, w, h, q.x, q.y) else {
                    prev = None;
                    continue;
                };
                if let Some(pv) = prev {
                    let g: f64 = v - pv;
                    if g > 0.0 {
                        sw += g;
                        sws += g * (f64::from(s) - 0.5) * 0.25;
                    }
                }
                prev = Some(v);
            }
            if sw > 1e-9 {
                let e = p + n * (sws / sw);
                if let (Some(u), Some(slot)) = (camera.pixel_to_normalised(&e), pts.get_mut(k)) {
                    *slot = u;
                    k += 1;
                }
            }
        }
        if k < EDGE_SAMPLES / 2 {
            return None;
        }
        let used = pts.get(..k)?;
        let mean = used.iter().sum::<Vector2<f64>>() / k as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in used {
            let d = q - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        // principal direction of the scatter matrix
        let theta = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
        *line = (mean, Vector2::new(libm::cos(theta), libm::sin(theta)));
    }
    let mut out = [Vector2::zeros(); 4];
    for (i, o) in out.iter_mut().enumerate() {
        // corner i is the intersection of edge i-1 (c[i-1] → c[i]) and edge i (c[i] → c[i+1])
        let (p1, d1) = lines[(i + 3) % 4];
        let (p2, d2) = lines[i];
        let den = d1.x * d2.y - d1.y * d2.x;
        if den.abs() < 1e-9 {
            return None;
        }
        let r = p2 - p1;
        let s = (r.x * d2.y - r.y * d2.x) / den;
        *o = p1 + d1 * s;
    }
    out.iter()
        .all(|p| p.x.is_finite() && p.y.is_finite())
        .then_some(out)
}

impl PoseSolver {
    /// Like [`PoseSolver::solve`] on corners already in normalised coordinates.
    pub fn solve_normalised(
        &mut self,
        n: &[Vector2<f64>; 4],
        size: f64,
    ) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
        let h = size / 2.0;
        let obj = [(-h, h), (h, h), (h, -h), (-h, -h)];
        for (i, (c, o)) in n.iter().zip(obj).enumerate() {
            self.img.set(i, Point2d::new(c.x, c.y)).ok()?;
            self.obj.set(i, Point3d::new(o.0, o.1, 0.0)).ok()?;
        }
        self.run()
    }
}
