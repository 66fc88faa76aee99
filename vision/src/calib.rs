//! Camera calibration (thesis 4.2): chessboard corners (OpenCV), `calibrateCamera`
//! (OpenCV's pinhole + k1 k2 p1 p2 k3 model), then a fit of the thesis's own model
//! (4.2-4.4: ρ_x, ρ_y, u0, v0, k_ud) to the same corners, written as the
//! `CameraModel` the graphs use.
//!
//! # Fitting the thesis's model
//! The thesis's model maps a distorted pixel to undistorted normalised coordinates,
//! `n(p; θ) = d (1 + k_ud |d|²)`, `d = ((u − u0)/ρ_x, (v − v0)/ρ_y)` (4.2-4.4). Given the
//! extrinsics `(R_i, t_i)` of image i, the board corner `X_j` has the normalised image
//! `m_ij = π(R_i X_j + t_i)` (π(x, y, z) = (x/z, y/z)). We minimise the undistortion
//! residual `Σ |n(p_ij; θ) − m_ij|²` over θ = (ρ_x, ρ_y, u0, v0, k_ud) by Gauss-Newton
//! (started at OpenCV's fx, fy, cx, cy and k_ud = −k1, the first-order inverse of
//! OpenCV's forward k1), then re-solve each image's extrinsics with the thesis model
//! (`solvePnP` on the undistorted normalised corners, identity camera matrix), and
//! alternate ten times. The reported thesis reprojection error is the RMS pixel
//! distance between the detected corners and `CameraModel::project(R_i X_j + t_i)`.
//!
//! Board: `cols x rows` *inner* corners, square edge `square` (m); board frame x along
//! a row, y along a column, z into the board; corners `(i s, j s, 0)` row by row, the
//! order of `findChessboardCorners`.

use dart_blocks::camera_model::CameraModel;
use dart_framework::math::StandardNormal;
use nalgebra::{DMatrix, DVector, Rotation3, UnitQuaternion, Vector2, Vector3};
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};
use rand::Rng;

/// A chessboard: inner corners and square edge (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Board {
    pub cols: usize,
    pub rows: usize,
    pub square: f64,
}

impl Board {
    /// Inner corners in the board frame, row by row.
    pub fn points(&self) -> Vec<Vector3<f64>> {
        let mut v = Vec::with_capacity(self.cols * self.rows);
        for j in 0..self.rows {
            for i in 0..self.cols {
                v.push(Vector3::new(
                    i as f64 * self.square,
                    j as f64 * self.square,
                    0.0,
                ));
            }
        }
        v
    }
}

/// Result of [`calibrate`].
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The thesis's model fitted to the corners.
    pub camera: CameraModel,
    /// OpenCV's fx, fy, cx, cy.
    pub opencv_k: [f64; 4],
    /// OpenCV's k1, k2, p1, p2, k3.
    pub opencv_dist: Vec<f64>,
    /// RMS reprojection errors, px.
    pub rms_opencv: f64,
    pub rms_thesis: f64,
    /// Which images had the board.
    pub found: Vec<bool>,
}

fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

/// Chessboard corners of a grey image (sub-pixel refined), px, row by row.
pub fn find_corners(img: &Mat, b: &Board) -> Result<Option<Vec<Vector2<f64>>>, String> {
    let mut corners = Vector::<Point2f>::new();
    let size = Size::new(b.cols as i32, b.rows as i32);
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !cv(calib3d::find_chessboard_corners(
        img,
        size,
        &mut corners,
        flags,
    ))? {
        return Ok(None);
    }
    let crit = cv(TermCriteria::new(3, 50, 1e-4))?;
    cv(imgproc::corner_sub_pix(
        img,
        &mut corners,
        Size::new(5, 5),
        Size::new(-1, -1),
        crit,
    ))?;
    Ok(Some(
        corners
            .iter()
            .map(|p| Vector2::new(f64::from(p.x), f64::from(p.y)))
            .collect(),
    ))
}

fn residuals(c: &CameraModel, px: &[Vector2<f64>], m: &[Vector2<f64>]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(2 * px.len());
    for (i, (p, mm)) in px.iter().zip(m).enumerate() {
        let n = c.pixel_to_normalised(p)?;
        r[2 * i] = n.x - mm.x;
        r[2 * i + 1] = n.y - mm.y;
    }
    Some(r)
}

fn with(c: &CameraModel, th: &[f64; 5]) -> CameraModel {
    CameraModel {
        rho_x: th[0],
        rho_y: th[1],
        u0: th[2],
        v0: th[3],
        k_ud: th[4],
        ..*c
    }
}

/// Gauss-Newton on θ = (ρx, ρy, u0, v0, k) with fixed normalised targets `m`.
fn fit_intrinsics(c: &CameraModel, px: &[Vector2<f64>], m: &[Vector2<f64>]) -> CameraModel {
    let mut th = [c.rho_x, c.rho_y, c.u0, c.v0, c.k_ud];
    for _ in 0..20 {
        let cam = with(c, &th);
        let Some(r0) = residuals(&cam, px, m) else {
            break;
        };
        let mut j = DMatrix::zeros(r0.len(), 5);
        for k in 0..5 {
            let h = if k == 4 { 1e-6 } else { 1e-4 };
            let mut t2 = th;
            t2[k] += h;
            let Some(r1) = residuals(&with(c, &t2), px, m) else {
                return cam;
            };
            j.set_column(k, &((r1 - &r0) / h));
        }
        let jt = j.transpose();
        let Some(step) = (&jt * &j).lu().solve(&(-(&jt * &r0))) else {
            break;
        };
        for k in 0..5 {
            th[k] += step[k];
        }
        if step.norm() < 1e-10 {
            break;
        }
    }
    with(c, &th)
}

/// Calibrates from grey images of a chessboard; needs the board in at least 5 images.
pub fn calibrate(images: &[Mat], b: &Board) -> Result<Calibration, String> {
    let first = images.first().ok_or("no images")?;
    let (w, h) = (first.cols(), first.rows());
    let obj = b.points();
    let mut found = vec![];
    let mut pxs: Vec<Vec<Vector2<f64>>> = vec![];
    for img in images {
        if img.cols() != w || img.rows() != h {
            return Err("all images must have the same size".into());
        }
        let c = find_corners(img, b)?;
        found.push(c.is_some());
        if let Some(c) = c {
            pxs.push(c);
        }
    }
    if pxs.len() < 5 {
        return Err(format!(
            "the board was found in {} images, at least 5 are needed",
            pxs.len()
        ));
    }
    // OpenCV calibration
    let mut op = Vector::<Vector<Point3f>>::new();
    let mut ip = Vector::<Vector<Point2f>>::new();
    for c in &pxs {
        op.push(
            obj.iter()
                .map(|p| Point3f::new(p.x as f32, p.y as f32, 0.0))
                .collect(),
        );
        ip.push(
            c.iter()
                .map(|p| Point2f::new(p.x as f32, p.y as f32))
                .collect(),
        );
    }
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let rms_opencv = cv(calib3d::calibrate_camera_def(
        &op,
        &ip,
        Size::new(w, h),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
    ))?;
    let kk = |r: i32, c: i32| cv(k.at_2d::<f64>(r, c).copied());
    let opencv_k = [kk(0, 0)?, kk(1, 1)?, kk(0, 2)?, kk(1, 2)?];
    let mut opencv_dist = vec![];
    for i in 0..dist.total() as i32 {
        opencv_dist.push(cv(dist.at::<f64>(i).copied())?);
    }
    let mut ext: Vec<(UnitQuaternion<f64>, Vector3<f64>)> = vec![];
    for (r, t) in rvecs.iter().zip(tvecs.iter()) {
        let g = |m: &Mat, i| cv(m.at::<f64>(i).copied());
        let rv = Vector3::new(g(&r, 0)?, g(&r, 1)?, g(&r, 2)?);
        ext.push((
            UnitQuaternion::from_scaled_axis(rv),
            Vector3::new(g(&t, 0)?, g(&t, 1)?, g(&t, 2)?),
        ));
    }
    // thesis model: alternate intrinsics (GN) and extrinsics (PnP on undistorted points)
    let mut cam = CameraModel {
        u0: opencv_k[2],
        v0: opencv_k[3],
        rho_x: opencv_k[0],
        rho_y: opencv_k[1],
        k_ud: -opencv_dist.first().copied().unwrap_or(0.0),
        width: w as u32,
        height: h as u32,
    };
    let all_px: Vec<Vector2<f64>> = pxs.iter().flatten().copied().collect();
    let eye = cv(Mat::eye(3, 3, opencv::core::CV_64F).and_then(|m| m.to_mat()))?;
    for _ in 0..10 {
        let m: Vec<Vector2<f64>> = ext
            .iter()
            .flat_map(|(q, t)| {
                obj.iter().map(move |p| {
                    let c = q * p + t;
                    Vector2::new(c.x / c.z, c.y / c.z)
                })
            })
            .collect();
        cam = fit_intrinsics(&cam, &all_px, &m);
        for (e, c) in ext.iter_mut().zip(&pxs) {
            let mut n = Vector::<opencv::core::Point2d>::new();
            for p in c {
                let u = cam
                    .pixel_to_normalised(p)
                    .ok_or("corner outside the model")?;
                n.push(opencv::core::Point2d::new(u.x, u.y));
            }
            let o: Vector<opencv::core::Point3d> = obj
                .iter()
                .map(|p| opencv::core::Point3d::new(p.x, p.y, 0.0))
                .collect();
            let sv = e.0.scaled_axis();
            let mut rv = cv(Mat::from_slice(&[sv.x, sv.y, sv.z]).and_then(|m| m.try_clone()))?;
            let mut tv = cv(Mat::from_slice(&[e.1.x, e.1.y, e.1.z]).and_then(|m| m.try_clone()))?;
            cv(calib3d::solve_pnp(
                &o,
                &n,
                &eye,
                &Mat::default(),
                &mut rv,
                &mut tv,
                true,
                calib3d::SOLVEPNP_ITERATIVE,
            ))?;
            let g = |m: &Mat, i| cv(m.at::<f64>(i).copied());
            *e = (
                UnitQuaternion::from_scaled_axis(Vector3::new(g(&rv, 0)?, g(&rv, 1)?, g(&rv, 2)?)),
                Vector3::new(g(&tv, 0)?, g(&tv, 1)?, g(&tv, 2)?),
            );
        }
    }
    cam.validate()?;
    let mut se = 0.0;
    let mut n = 0usize;
    for ((q, t), c) in ext.iter().zip(&pxs) {
        for (p, px) in obj.iter().zip(c) {
            let pr = cam
                .project(&(q * p + t))
                .ok_or("a corner does not project")?;
            se += (pr - px).norm_squared();
            n += 1;
        }
    }
    Ok(Calibration {
        camera: cam,
        opencv_k,
        opencv_dist,
        rms_opencv,
        rms_thesis: (se / n.max(1) as f64).sqrt(),
        found,
    })
}

/// Renders a chessboard seen by `camera` with the board frame at `(q_cam_board,
/// t_cam_board)` (3x3 supersampling, white margin of one square, grey background,
/// Gaussian noise σ `noise`), for tests and tools. Row-major grey pixels.
pub fn render_chessboard(
    camera: &CameraModel,
    b: &Board,
    q_cam_board: &UnitQuaternion<f64>,
    t_cam_board: &Vector3<f64>,
    noise: f64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Vec<u8> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let r_board_cam: Rotation3<f64> = q_cam_board.inverse().to_rotation_matrix();
    let o = r_board_cam * (-t_cam_board);
    let s = b.square;
    let mut out = vec![0u8; w * h];
    for v in 0..h {
        for u in 0..w {
            let mut acc = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let px = Vector2::new(
                        u as f64 + (f64::from(sx) - 1.0) / 3.0,
                        v as f64 + (f64::from(sy) - 1.0) / 3.0,
                    );
                    let mut val = 110.0;
                    if let Some(r) = camera.pixel_to_ray(&px) {
                        let d = r_board_cam * r;
                        if d.z.abs() > 1e-12 {
                            let l = -o.z / d.z;
                            if l > 0.0 {
                                let x = (o.x + l * d.x) / s;
                                let y = (o.y + l * d.y) / s;
                                let (c, rr) = (b.cols as f64, b.rows as f64);
                                if x >= -2.0 && y >= -2.0 && x < c + 1.0 && y < rr + 1.0 {
                                    val = 230.0;
                                    if x >= -1.0 && y >= -1.0 && x < c && y < rr {
                                        let a = (x.floor() as i64 + y.floor() as i64).rem_euclid(2);
                                        if a == 0 {
                                            val = 20.0;
                                        }
                                    }
                                }
                            }
                        }
                    }
                    acc += val;
                }
            }
            let n: f64 = noise * rng.sample::<f64, _>(StandardNormal);
            out[v * w + u] = (acc / 9.0 + n).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn recovers_the_thesis_model_from_rendered_boards() {
        let truth = CameraModel {
            u0: 326.0,
            v0: 334.0,
            rho_x: 505.0,
            rho_y: 498.0,
            k_ud: 0.12,
            width: 660,
            height: 660,
        };
        let b = Board {
            cols: 9,
            rows: 6,
            square: 0.04,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let centre = Vector3::new(4.0 * 0.04, 2.5 * 0.04, 0.0);
        let mut images = vec![];
        for (ax, ay, az, dx, dy, z) in [
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.55),
            (0.4, 0.0, 0.1, -0.08, 0.03, 0.6),
            (-0.4, 0.1, -0.1, 0.08, -0.04, 0.6),
            (0.0, 0.45, 0.2, 0.05, 0.08, 0.65),
            (0.1, -0.45, -0.3, -0.06, -0.08, 0.6),
            (0.3, 0.3, 0.5, 0.1, 0.1, 0.7),
            (-0.3, -0.3, 1.2, -0.1, 0.05, 0.7),
            (0.2, -0.2, -0.8, 0.12, -0.1, 0.55),
        ] {
            let q = UnitQuaternion::from_euler_angles(ax, ay, az);
            // board centre on the optical axis (shifted), board turned by q
            let t = Vector3::new(dx, dy, z) - q * centre;
            let px = render_chessboard(&truth, &b, &q, &t, 1.0, &mut rng);
            let m = Mat::new_rows_cols_with_data(660, 660, &px)
                .unwrap()
                .try_clone()
                .unwrap();
            images.push(m);
        }
        let c = calibrate(&images, &b).unwrap();
        eprintln!("{c:?}");
        assert!(c.found.iter().filter(|f| **f).count() >= 7);
        let cam = c.camera;
        assert!((cam.rho_x - truth.rho_x).abs() < 1.0, "{cam:?}");
        assert!((cam.rho_y - truth.rho_y).abs() < 1.0, "{cam:?}");
        assert!((cam.u0 - truth.u0).abs() < 0.5, "{cam:?}");
        assert!((cam.v0 - truth.v0).abs() < 0.5, "{cam:?}");
        assert!((cam.k_ud - truth.k_ud).abs() < 0.003, "{cam:?}");
        assert!(c.rms_thesis < 0.15, "{}", c.rms_thesis);
    }

    #[test]
    fn too_few_boards_is_an_error() {
        let blank =
            Mat::new_rows_cols_with_default(100, 100, opencv::core::CV_8UC1, 128.into()).unwrap();
        let b = Board {
            cols: 9,
            rows: 6,
            square: 0.04,
        };
        let e = calibrate(&[blank], &b).unwrap_err();
        assert!(e.contains("at least 5"), "{e}");
    }
}
