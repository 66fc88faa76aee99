//! Camera model of the thesis's vision system (4.1-4.4) and its attitude vector
//! Φ = [φ, θ, ψ] (4.5) with the rotation matrix R_xyz(Φ) of (4.9).
//!
//! This is a library module (no block): the vision, estimator and simulator blocks use it.
//!
//! # Pinhole with barrel distortion (4.2-4.4)
//!
//! A pixel `(u, v)` of the *distorted* image maps to the normalised (undistorted) image
//! coordinates of the ray through it, in the camera frame (x right, y down, z along the
//! optical axis):
//!
//! ```text
//! x^c/z^c = (u − u0)(1 + k_ud r²)/ρ_x        (4.2)
//! y^c/z^c = (v − v0)(1 + k_ud r²)/ρ_y        (4.3)
//! r²      = (u − u0)²/ρ_x² + (v − v0)²/ρ_y²   (4.4)   (r from the distorted pixel)
//! ```
//!
//! Writing `d = ((u − u0)/ρ_x, (v − v0)/ρ_y)` (distorted normalised coordinates) and
//! `n = (x/z, y/z)`, this is `n = d (1 + k_ud |d|²)`: a radial map `r_n = r_d (1 + k_ud r_d²)`.
//! [`CameraModel::pixel_to_ray`] evaluates it directly. [`CameraModel::project`] (3-D point
//! in the camera frame → pixel) inverts it: it solves the cubic `k_ud r_d³ + r_d − r_n = 0`
//! for `r_d` by Newton's method started at `r_d = r_n` (monotone convergence for either sign
//! of `k_ud`, since the cubic is convex for `k_ud > 0` and concave for `k_ud < 0` on
//! `r_d ≥ 0`), to a step below 1e-12 within 50 iterations, and scales `d = n r_d / r_n`.
//!
//! Sign: `k_ud > 0` is barrel distortion (the image of a ray lies nearer the centre than
//! the pinhole image, r_d < r_n), `k_ud < 0` pincushion.
//! The map is one-to-one only while `dr_n/dr_d = 1 + 3 k_ud r_d² > 0`. For `k_ud < 0`
//! pixels beyond `r_d² = −1/(3 k_ud)` fold back; `pixel_to_ray` returns `None`
//! there, and `project` returns `None` for rays with `r_n > (2/3) r_d,max`, the largest
//! reachable radius. Both return `None` for non-finite input, and `project` for points on
//! or behind the camera plane (`z ≤ 0`).
//!
//! Parameters: `u0`, `v0` principal point, px; `rho_x`, `rho_y` focal length over pixel
//! size, px; `k_ud` distortion, dimensionless (per unit normalised radius squared);
//! `width`, `height` image size, px. Pixel `(0, 0)` is the centre of the top-left pixel.
//!
//! # Attitude vector (4.5) and R_xyz (4.9)
//!
//! Φ = [φ, θ, ψ] is the attitude of the marker with respect to the camera. The thesis
//! gives R_xyz(Φ) of (4.9) element by element; [`r_xyz`] transcribes it exactly. It is a
//! proper rotation and equals (test `r_xyz_is_this_composition`)
//!
//! ```text
//! R_xyz(Φ) = (R_x(θ) R_y(ψ) R_z(φ))ᵀ = R_z(−φ) R_y(−ψ) R_x(−θ)
//!          = nalgebra Rotation3::from_euler_angles(−θ, −ψ, −φ)
//! ```
//!
//! so, despite its name, it is *not* "φ about x, θ about y, ψ about z": in the thesis's
//! camera-like axes φ (roll) turns about the optical axis z, θ (pitch) about x (right),
//! ψ (yaw, heading relative to the marker) about y (vertical), and the matrix is the
//! transpose (inverse) of the x-y-z sequence of those elementary rotations. ψ is the
//! middle angle of the sequence: it is confined to [−π/2, π/2] and the decomposition
//! [`euler_from_r_xyz`] is singular at ψ = ±π/2 (the marker seen edge-on, where vision
//! has no attitude anyway); φ and θ lie in (−π, π].
//!
//! Following (4.8), R_xyz(Φ) maps camera coordinates into the marker's frame. We use it
//! with the *camera-like marker frame* m′ (the marker frame of `frames` turned by π about
//! its x: x right, y down, z into the marker), so that Φ = 0 when the camera faces the
//! marker squarely: `R_xyz(Φ) = R_m′_cam = F · R_marker_cam`, `F = diag(1, −1, −1)`.
//! [`euler_from_q_cam_marker`] and [`q_cam_marker_from_euler`] convert between Φ and
//! the `MarkerPose::q_cam_marker` of the vision messages.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Newton iterations allowed when inverting the distortion.
const MAX_ITER: usize = 50;
/// Convergence threshold on the Newton step of the distorted radius (normalised units).
const TOL: f64 = 1e-12;

/// Largest image side of a camera model, px (the AprilTag library's limit).
pub const MAX_SIDE: u32 = 32767;
/// Narrowest field of view [`CameraModel::validate`] accepts, degrees (a 3000 mm lens
/// on a full-frame sensor sees 0.7 degrees).
pub const MIN_FOV_DEG: f64 = 0.1;
/// Widest field of view of the pinhole model, degrees (at 180 it is infinite).
pub const MAX_FOV_DEG: f64 = 179.0;

/// Pinhole camera with the one-coefficient radial distortion of (4.2-4.4).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    /// Principal point, px.
    pub u0: f64,
    pub v0: f64,
    /// Focal length over pixel size, px.
    pub rho_x: f64,
    pub rho_y: f64,
    /// Distortion coefficient k_ud of (4.2-4.3), dimensionless.
    pub k_ud: f64,
    /// Image size, px.
    pub width: u32,
    pub height: u32,
}

impl Default for CameraModel {
    /// The 660x660 camera of 4.4.2: ρ = 500 px, principal point at the centre, no distortion.
    fn default() -> Self {
        Self {
            u0: 330.0,
            v0: 330.0,
            rho_x: 500.0,
            rho_y: 500.0,
            k_ud: 0.0,
            width: 660,
            height: 660,
        }
    }
}

impl CameraModel {
    /// Semantic checks beyond what serde gives: positive finite focal lengths, finite rest.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [self.u0, self.v0, self.rho_x, self.rho_y, self.k_ud]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err("camera parameters must be finite".into());
        }
        if self.rho_x <= 0.0 || self.rho_y <= 0.0 {
            return Err("rho_x and rho_y must be positive".into());
        }
        if self.width == 0 || self.height == 0 {
            return Err("width and height must be positive".into());
        }
        if self.width > MAX_SIDE || self.height > MAX_SIDE {
            return Err(format!(
                "an image of {}x{} px: at most {MAX_SIDE} px per side",
                self.width, self.height
            ));
        }
        for (name, rho, side, axis) in [
            ("rho_x", self.rho_x, self.width, "horizontal"),
            ("rho_y", self.rho_y, self.height, "vertical"),
        ] {
            // the pinhole field of view of (4.1): 2 atan(side / 2 rho)
            let fov = 2.0 * libm::atan(f64::from(side) / (2.0 * rho)).to_degrees();
            if !(MIN_FOV_DEG..=MAX_FOV_DEG).contains(&fov) {
                return Err(format!(
                    "{name} {rho:?} px gives a {axis} field of view of {fov:.3} degrees over \
                     {side} px; a camera sees {MIN_FOV_DEG} to {MAX_FOV_DEG} degrees"
                ));
            }
        }
        for (name, c, side) in [("u0", self.u0, self.width), ("v0", self.v0, self.height)] {
            if !(-0.5..=f64::from(side) - 0.5).contains(&c) {
                return Err(format!(
                    "{name} {c:?} px: the principal point lies outside the {}x{} px image",
                    self.width, self.height
                ));
            }
        }
        Ok(())
    }

    /// Distorted normalised coordinates d of pixel `px` (the terms of (4.4)).
    fn distorted_normalised(&self, px: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.u0) / self.rho_x, (px.y - self.v0) / self.rho_y)
    }

    /// Whether the model is one-to-one at distorted radius² `r2` (1 + 3 k_ud r² > 0).
    fn invertible_at(&self, r2: f64) -> bool {
        1.0 + 3.0 * self.k_ud * r2 > 0.0
    }

    /// Normalised undistorted coordinates `(x^c/z^c, y^c/z^c)` of pixel `px` (4.2-4.4).
    /// `None` for non-finite input or beyond the fold of a negative `k_ud`.
    pub fn pixel_to_normalised(&self, px: &Vector2<f64>) -> Option<Vector2<f64>> {
        if !(px.x.is_finite() && px.y.is_finite()) {
            return None;
        }
        let d = self.distorted_normalised(px);
        let r2 = d.x * d.x + d.y * d.y; // (4.4)
        if !self.invertible_at(r2) {
            return None;
        }
        let s = 1.0 + self.k_ud * r2;
        Some(Vector2::new(d.x * s, d.y * s)) // (4.2), (4.3)
    }

    /// The ray through pixel `px` in the camera frame, scaled to z^c = 1:
    /// `(x^c/z^c, y^c/z^c, 1)` of (4.2-4.3). Multiply by the depth z^c to get Q^c (4.1).
    pub fn pixel_to_ray(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.pixel_to_normalised(px)
            .map(|n| Vector3::new(n.x, n.y, 1.0))
    }

    /// The pixel at which the point `p_cam` (camera frame, any scale) is imaged: the
    /// inverse of (4.2-4.4). `None` when `z ≤ 0`, non-finite, outside the invertible
    /// region, or if Newton does not converge.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(p_cam.x.is_finite() && p_cam.y.is_finite() && p_cam.z.is_finite()) || p_cam.z <= 0.0 {
            return None;
        }
        let n = Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        let rn = n.norm();
        if !rn.is_finite() {
            return None;
        }
        let scale = if rn == 0.0 {
            1.0
        } else {
            let rd = self.undistort_radius(rn)?;
            rd / rn
        };
        let d = n * scale;
        Some(Vector2::new(
            self.u0 + self.rho_x * d.x,
            self.v0 + self.rho_y * d.y,
        ))
    }

    /// Solves k r_d³ + r_d − r_n = 0 for the distorted radius r_d ≥ 0 (Newton).
    fn undistort_radius(&self, rn: f64) -> Option<f64> {
        let k = self.k_ud;
        if k == 0.0 {
            return Some(rn);
        }
        if k < 0.0 {
            // largest reachable undistorted radius: at r_d² = −1/(3k), r_n = (2/3) r_d
            let rd_max = (-1.0 / (3.0 * k)).sqrt();
            if rn >= rd_max * (2.0 / 3.0) {
                return None;
            }
        }
        let mut rd = rn;
        for _ in 0..MAX_ITER {
            let g = k * rd * rd * rd + rd - rn;
            let dg = 3.0 * k * rd * rd + 1.0;
            if dg <= 0.0 || !dg.is_finite() {
                return None;
            }
            let step = g / dg;
            rd -= step;
            if step.abs() <= TOL * rd.abs().max(1.0) {
                return (rd.is_finite() && self.invertible_at(rd * rd)).then_some(rd);
            }
        }
        None
    }

    /// Whether pixel `px` lies inside the image (pixel centres 0..width-1, 0..height-1).
    pub fn contains(&self, px: &Vector2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x <= f64::from(self.width) - 0.5
            && px.y <= f64::from(self.height) - 0.5
    }
}

/// The thesis's attitude vector Φ = [φ, θ, ψ] (4.5), rad: the attitude of the marker
/// with respect to the camera. See the module doc for the axes of each angle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Euler {
    /// φ: about the optical axis (roll of the image).
    pub phi: f64,
    /// θ: about the camera x axis (right).
    pub theta: f64,
    /// ψ: about the camera y axis (vertical): heading relative to the marker.
    pub psi: f64,
}

impl Euler {
    pub const fn new(phi: f64, theta: f64, psi: f64) -> Self {
        Self { phi, theta, psi }
    }
    pub fn to_vector(self) -> Vector3<f64> {
        Vector3::new(self.phi, self.theta, self.psi)
    }
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v.x, v.y, v.z)
    }
    pub fn is_finite(&self) -> bool {
        self.phi.is_finite() && self.theta.is_finite() && self.psi.is_finite()
    }
}

/// R_xyz(Φ) of (4.9), element by element as printed (c = cos, s = sin).
#[rustfmt::skip]
pub fn r_xyz(e: &Euler) -> Matrix3<f64> {
    let (sf, cf) = libm::sincos(e.phi);
    let (st, ct) = libm::sincos(e.theta);
    let (sp, cp) = libm::sincos(e.psi);
    Matrix3::new(
        cf * cp,   cf * sp * st + sf * ct,   -cf * sp * ct + sf * st,
        -sf * cp,  -sf * sp * st + cf * ct,  sf * sp * ct + cf * st,
        sp,        -cp * st,                 cp * ct,
    )
}

/// Φ of a rotation matrix of the form (4.9): ψ = asin R31, θ = atan2(−R32, R33),
/// φ = atan2(−R21, R11). Exact inverse of [`r_xyz`] for |ψ| < π/2, θ, φ in (−π, π].
pub fn euler_from_r_xyz(r: &Matrix3<f64>) -> Euler {
    let psi = libm::asin(r[(2, 0)].clamp(-1.0, 1.0));
    let theta = libm::atan2(-r[(2, 1)], r[(2, 2)]);
    let phi = libm::atan2(-r[(1, 0)], r[(0, 0)]);
    Euler::new(phi, theta, psi)
}

/// F: marker frame (x right, y up, z out of the face) → camera-like marker frame m′
/// (x right, y down, z into the face).
pub fn r_mprime_marker() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// Φ from a vision marker attitude `q_cam_marker` (marker axes in the camera frame):
/// R_xyz(Φ) = F · R_marker_cam = F · q_cam_markerᵀ. Φ = 0 when the camera squarely faces
/// the marker (camera x = marker x, camera y = −marker y).
pub fn euler_from_q_cam_marker(q_cam_marker: &UnitQuaternion<f64>) -> Euler {
    let r_marker_cam = q_cam_marker.inverse().to_rotation_matrix();
    euler_from_r_xyz((r_mprime_marker() * r_marker_cam).matrix())
}

/// Inverse of [`euler_from_q_cam_marker`].
pub fn q_cam_marker_from_euler(e: &Euler) -> UnitQuaternion<f64> {
    let r_mprime_cam = Rotation3::from_matrix_unchecked(r_xyz(e));
    let r_marker_cam = r_mprime_marker().inverse() * r_mprime_cam;
    UnitQuaternion::from_rotation_matrix(&r_marker_cam.inverse())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(k: f64) -> CameraModel {
        CameraModel {
            k_ud: k,
            ..CameraModel::default()
        }
    }

    #[test]
    fn hand_computed_values_of_4_2_to_4_4() {
        // u0 = v0 = 330, ρ = 500, k = 0.1, pixel (430, 330): d = (0.2, 0), r² = 0.04,
        // 1 + k r² = 1.004, x/z = 0.2008, y/z = 0.
        let n = cam(0.1)
            .pixel_to_normalised(&Vector2::new(430.0, 330.0))
            .unwrap();
        assert!((n.x - 0.2008).abs() < 1e-15 && n.y == 0.0, "{n}");
        // ρ_x = 500, ρ_y = 400, k = −0.2, pixel (580, 130): d = (0.5, −0.5), r² = 0.5,
        // 1 + k r² = 0.9: x/z = 0.45, y/z = −0.45.
        let c = CameraModel {
            rho_y: 400.0,
            k_ud: -0.2,
            ..CameraModel::default()
        };
        let ray = c.pixel_to_ray(&Vector2::new(580.0, 130.0)).unwrap();
        assert!(
            (ray - Vector3::new(0.45, -0.45, 1.0)).norm() < 1e-15,
            "{ray}"
        );
        // and back: the point (0.9, −0.9, 2) is imaged at that pixel
        let px = c.project(&Vector3::new(0.9, -0.9, 2.0)).unwrap();
        assert!((px - Vector2::new(580.0, 130.0)).norm() < 1e-9, "{px}");
        // principal point: the optical axis
        assert_eq!(
            c.pixel_to_ray(&Vector2::new(330.0, 330.0)),
            Some(Vector3::new(0.0, 0.0, 1.0))
        );
        assert_eq!(
            c.project(&Vector3::new(0.0, 0.0, 3.0)),
            Some(Vector2::new(330.0, 330.0))
        );
    }

    #[test]
    fn round_trip_over_the_image() {
        for k in [-0.3, -0.1, -0.01, 0.0, 0.05, 0.2, 0.4] {
            let c = cam(k);
            let mut worst: f64 = 0.0;
            for iu in 0..=33 {
                for iv in 0..=33 {
                    let p = Vector2::new(f64::from(iu) * 20.0 - 0.5, f64::from(iv) * 20.0 - 0.5);
                    let ray = c.pixel_to_ray(&p).unwrap();
                    // any depth along the ray projects to the same pixel
                    for depth in [0.3, 4.0] {
                        let back = c.project(&(ray * depth)).unwrap();
                        worst = worst.max((back - p).norm());
                    }
                }
            }
            assert!(worst < 1e-9, "k_ud {k}: worst {worst} px");
        }
    }

    #[test]
    fn distortion_moves_points_the_right_way() {
        // k > 0: a pixel off-centre sees a ray further out than the pinhole would, so a
        // point projects nearer the centre than without distortion; k < 0 the opposite.
        let p = Vector3::new(0.5, 0.3, 1.0);
        let plain = cam(0.0).project(&p).unwrap();
        assert!((plain - Vector2::new(580.0, 480.0)).norm() < 1e-12);
        let rp = (cam(0.2).project(&p).unwrap() - Vector2::new(330.0, 330.0)).norm();
        let rm = (cam(-0.2).project(&p).unwrap() - Vector2::new(330.0, 330.0)).norm();
        let r0 = (plain - Vector2::new(330.0, 330.0)).norm();
        assert!(rp < r0 && rm > r0, "{rp} {r0} {rm}");
        // the solved radius satisfies the cubic
        let k = 0.2;
        let rn = (0.5f64 * 0.5 + 0.3 * 0.3).sqrt();
        let rd = rp / 500.0;
        assert!((k * rd * rd * rd + rd - rn).abs() < 1e-14);
    }

    #[test]
    fn rejects_what_it_cannot_image() {
        let c = cam(-0.3);
        assert_eq!(c.project(&Vector3::new(0.0, 0.0, -1.0)), None);
        assert_eq!(c.project(&Vector3::new(1.0, 0.0, 0.0)), None);
        assert_eq!(c.project(&Vector3::new(f64::NAN, 0.0, 1.0)), None);
        assert_eq!(c.project(&Vector3::new(f64::INFINITY, 0.0, 1.0)), None);
        assert_eq!(c.pixel_to_ray(&Vector2::new(f64::NAN, 1.0)), None);
        // fold of k = −0.3: r_d² = 1/0.9, r_n max = (2/3) r_d,max ≈ 0.7027
        let rdmax = (1.0f64 / 0.9).sqrt();
        assert!(c.project(&Vector3::new(0.70, 0.0, 1.0)).is_some());
        assert_eq!(c.project(&Vector3::new(0.71, 0.0, 1.0)), None);
        assert_eq!(
            c.pixel_to_ray(&Vector2::new(330.0 + 500.0 * rdmax * 1.01, 330.0)),
            None
        );
        let d = CameraModel::default();
        assert!(d.contains(&Vector2::new(0.0, 659.0)) && d.contains(&Vector2::new(659.5, -0.5)));
        assert!(!d.contains(&Vector2::new(-0.6, 5.0)) && !d.contains(&Vector2::new(5.0, 660.0)));
        assert!(CameraModel::default().validate().is_ok());
        assert!(
            CameraModel {
                rho_x: 0.0,
                ..CameraModel::default()
            }
            .validate()
            .is_err()
        );
        // an absurd focal length: 2 atan(330 / 1e300) is no field of view
        let e = CameraModel {
            rho_x: 1e300,
            ..CameraModel::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            e.starts_with("rho_x 1e300 px gives a horizontal field of view of 0.000 degrees"),
            "{e}"
        );
        // 2 atan(330 / 2.0) = 179.31 degrees: too wide; 2 atan(330 / 2.9) = 178.99: not
        let wide = |rho| {
            CameraModel {
                rho_y: rho,
                ..CameraModel::default()
            }
            .validate()
        };
        assert!(wide(2.0).is_err() && wide(2.9).is_ok());
        let e = CameraModel {
            width: u32::MAX,
            ..CameraModel::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e,
            "an image of 4294967295x660 px: at most 32767 px per side"
        );
        let e = CameraModel {
            v0: 700.0,
            ..CameraModel::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e,
            "v0 700.0 px: the principal point lies outside the 660x660 px image"
        );
    }

    #[test]
    fn deserialises_as_a_parameter() {
        let c: CameraModel = ron::from_str(
            "(u0: 329.5, v0: 330.0, rho_x: 510.0, rho_y: 505.0, k_ud: -0.05, width: 660, height: 660)",
        )
        .unwrap();
        assert_eq!(c.rho_y, 505.0);
        assert!(ron::from_str::<CameraModel>("(u0: 1.0)").is_err());
    }

    fn angles() -> Vec<Euler> {
        let mut v = Vec::new();
        for phi in [-2.5, -0.4, 0.0, 0.3, 3.0] {
            for theta in [-3.0, -0.7, 0.0, 0.2, 1.9] {
                for psi in [-1.4, -0.3, 0.0, 0.5, 1.2] {
                    v.push(Euler::new(phi, theta, psi));
                }
            }
        }
        v
    }

    #[test]
    fn r_xyz_is_a_proper_rotation() {
        for e in angles() {
            let r = r_xyz(&e);
            assert!(
                (r * r.transpose() - Matrix3::identity()).norm() < 1e-14,
                "{e:?}"
            );
            assert!((r.determinant() - 1.0).abs() < 1e-14, "{e:?}");
        }
    }

    #[test]
    fn r_xyz_is_this_composition() {
        let rx = |a: f64| Rotation3::from_axis_angle(&Vector3::x_axis(), a);
        let ry = |a: f64| Rotation3::from_axis_angle(&Vector3::y_axis(), a);
        let rz = |a: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), a);
        for e in angles() {
            let r = r_xyz(&e);
            let comp = (rx(e.theta) * ry(e.psi) * rz(e.phi)).inverse();
            assert!((r - comp.matrix()).norm() < 1e-14, "{e:?}");
            let alt = rz(-e.phi) * ry(-e.psi) * rx(-e.theta);
            assert!((r - alt.matrix()).norm() < 1e-14, "{e:?}");
            let eul = Rotation3::from_euler_angles(-e.theta, -e.psi, -e.phi);
            assert!((r - eul.matrix()).norm() < 1e-14, "{e:?}");
        }
        // and it is NOT the literal "φ about x, θ about y, ψ about z" sequence
        let e = Euler::new(0.3, 0.2, 0.1);
        let naive = rx(e.phi) * ry(e.theta) * rz(e.psi);
        assert!((r_xyz(&e) - naive.matrix()).norm() > 0.1);
        assert!((r_xyz(&e) - naive.matrix().transpose()).norm() > 0.1);
    }

    #[test]
    fn euler_round_trips() {
        for e in angles() {
            let back = euler_from_r_xyz(&r_xyz(&e));
            let d = back.to_vector() - e.to_vector();
            assert!(d.norm() < 1e-12, "{e:?} -> {back:?}");
            let q = q_cam_marker_from_euler(&e);
            let back = euler_from_q_cam_marker(&q);
            assert!((back.to_vector() - e.to_vector()).norm() < 1e-12, "{e:?}");
        }
    }

    #[test]
    fn facing_the_marker_is_zero() {
        // marker x = camera x, marker y (up) = −camera y (down), marker z = −camera z
        let q = UnitQuaternion::from_rotation_matrix(&r_mprime_marker());
        let e = euler_from_q_cam_marker(&q);
        assert!(e.to_vector().norm() < 1e-15, "{e:?}");
        // camera turned right by 0.2 rad about its (down) y axis: the marker appears
        // rotated the other way, R_m'_cam = R_y(0.2) = R_y(−ψ): ψ = −0.2.
        let r_mprime_cam = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.2);
        let q_cam_marker =
            UnitQuaternion::from_rotation_matrix(&(r_mprime_marker().inverse() * r_mprime_cam))
                .inverse();
        let e = euler_from_q_cam_marker(&q_cam_marker);
        assert!(
            (e.to_vector() - Vector3::new(0.0, 0.0, -0.2)).norm() < 1e-14,
            "{e:?}"
        );
    }
}
