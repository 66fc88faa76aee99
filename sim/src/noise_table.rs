//! The pose-error model of the simulated vision (`marker_camera`): error statistics as
//! a function of the tag's apparent side `s = fx · size / z^c` (px), on which a
//! detector's corner accuracy depends whatever the tag's size and distance, and of the
//! view angle θ between the tag's normal and the line of sight (rad): a small tag seen
//! face-on has a poorly determined tilt (the perspective cue vanishes), one seen
//! obliquely a well determined one that is sometimes the wrong solution.
//!
//! A row `(s, θ, lateral, depth, attitude, flip, depth_bias)` gives, for a tag at
//! distance d = |Q^c|, in its line-of-sight frame ([`line_of_sight_axes`]): σ of each
//! error across the line of sight = d · lateral (the bearing, rad); an error along it
//! (the range) of mean d · depth_bias and σ d · depth (relative; small blurred tags look
//! closer, docs/vision.md); σ of each attitude component = attitude (rad, rotation vector in the
//! marker frame); and the probability `flip` that the attitude is the other solution of
//! the planar pose ambiguity ([`flip_ambiguity`]). The rows form a grid: every side with
//! every view angle, sorted by side then angle. Values are interpolated bilinearly and
//! held at the edges of the grid.
//!
//! The default table is fitted to the rendered path (`camera_render` →
//! `marker_detector` with its defaults, 660x660, ρ 500 px, k_ud 0.1, noise σ 2 grey
//! levels, blur) by `dart vision-fit` (sim/src/noise_fit.rs, docs/vision.md). The
//! thesis's one real-system figure, 4.2 mm std of the altitude at 4 m with a 0.16 m tag
//! (4.6.1, with gimbal dynamics), is a bearing error of 1.05e-3 rad at s = 20 px, 17
//! times this table's 6e-5 rad.

use nalgebra::{UnitQuaternion, Vector3};

/// `(side px, view rad, lateral rad, depth relative, attitude rad, flip probability,
/// depth bias relative)` rows, fitted by `dart vision-fit --frames 8000`.
pub const DEFAULT_NOISE_TABLE: &str = "[(11.8, 0.060, 9.894e-5, 5.895e-3, 4.817e-2, 0.500, -1.06e-2), (11.8, 0.210, 1.017e-4, 6.298e-3, 2.532e-2, 0.493, -8.02e-3), (11.8, 0.400, 1.186e-4, 5.485e-3, 1.868e-2, 0.310, -9.05e-3), (11.8, 0.700, 1.186e-4, 5.485e-3, 1.868e-2, 0.310, -9.05e-3), (15.4, 0.060, 7.129e-5, 3.284e-3, 3.708e-2, 0.429, -9.57e-3), (15.4, 0.210, 9.028e-5, 4.873e-3, 2.071e-2, 0.352, -8.54e-3), (15.4, 0.400, 8.968e-5, 4.040e-3, 1.417e-2, 0.201, -8.89e-3), (15.4, 0.700, 8.832e-5, 4.403e-3, 1.059e-2, 0.086, -9.14e-3), (18.4, 0.060, 6.049e-5, 3.178e-3, 2.729e-2, 0.429, -6.97e-3), (18.4, 0.210, 6.815e-5, 3.054e-3, 1.308e-2, 0.254, -5.72e-3), (18.4, 0.400, 6.819e-5, 3.362e-3, 9.774e-3, 0.133, -6.06e-3), (18.4, 0.700, 6.030e-5, 2.931e-3, 7.530e-3, 0.057, -6.50e-3), (22.4, 0.060, 3.942e-5, 2.186e-3, 1.721e-2, 0.296, -3.20e-3), (22.4, 0.210, 3.449e-5, 1.871e-3, 6.458e-3, 0.075, -2.60e-3), (22.4, 0.400, 3.386e-5, 1.757e-3, 4.642e-3, 0.009, -2.91e-3), (22.4, 0.700, 3.428e-5, 2.195e-3, 4.576e-3, 0.011, -2.97e-3), (28.3, 0.060, 3.226e-5, 1.161e-3, 8.433e-3, 0.139, -6.61e-4), (28.3, 0.210, 2.002e-5, 8.987e-4, 3.866e-3, 0.007, -5.10e-4), (28.3, 0.400, 2.051e-5, 9.781e-4, 2.585e-3, 0.000, -6.08e-4), (28.3, 0.700, 2.212e-5, 1.043e-3, 2.294e-3, 0.000, -6.77e-4), (37.9, 0.060, 2.189e-5, 5.329e-4, 4.607e-3, 0.048, -1.72e-4), (37.9, 0.210, 1.481e-5, 5.398e-4, 2.448e-3, 0.000, 2.15e-6), (37.9, 0.400, 1.411e-5, 4.954e-4, 1.419e-3, 0.000, 7.29e-7), (37.9, 0.700, 1.500e-5, 6.101e-4, 1.441e-3, 0.000, -1.63e-4), (56.1, 0.060, 2.126e-5, 2.924e-4, 2.838e-3, 0.000, -5.22e-5), (56.1, 0.210, 1.320e-5, 3.040e-4, 1.350e-3, 0.000, -3.66e-6), (56.1, 0.400, 1.134e-5, 3.008e-4, 9.327e-4, 0.000, -4.31e-5), (56.1, 0.700, 1.190e-5, 3.125e-4, 8.895e-4, 0.000, -4.42e-5), (91.7, 0.060, 3.789e-5, 1.867e-4, 2.213e-3, 0.015, -4.73e-5), (91.7, 0.210, 1.766e-5, 1.920e-4, 9.003e-4, 0.000, -1.06e-5), (91.7, 0.400, 1.296e-5, 1.892e-4, 5.195e-4, 0.000, 1.63e-5), (91.7, 0.700, 1.520e-5, 1.583e-4, 4.832e-4, 0.000, 5.06e-5)]";

/// One row: (side px, view angle rad, lateral rad, depth relative, attitude rad, flip
/// probability, depth bias relative).
pub type Row = (f64, f64, f64, f64, f64, f64, f64);

/// Error statistics of one detection.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseSigma {
    /// σ of the x^c and y^c errors over the distance, rad.
    pub lateral: f64,
    /// σ of the z^c error over the distance.
    pub depth: f64,
    /// σ per attitude component, rad.
    pub attitude: f64,
    /// Probability of the flipped solution.
    pub flip: f64,
    /// Mean z^c error over the distance.
    pub depth_bias: f64,
}

impl PoseSigma {
    fn lerp(&self, b: &Self, t: f64) -> Self {
        let l = |x: f64, y: f64| x + t * (y - x);
        Self {
            lateral: l(self.lateral, b.lateral),
            depth: l(self.depth, b.depth),
            attitude: l(self.attitude, b.attitude),
            flip: l(self.flip, b.flip),
            depth_bias: l(self.depth_bias, b.depth_bias),
        }
    }
}

/// The rotation (camera frame) from a tag's true attitude to the other solution of the
/// planar pose ambiguity: its normal n mirrored about the line of sight l (tag →
/// camera) in the plane of both, i.e. a rotation about n × l by twice their angle.
/// The identity when n and l are parallel (no ambiguity) or opposite.
pub fn flip_ambiguity(
    p_marker_cam: &Vector3<f64>,
    q_cam_marker: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let n = q_cam_marker * Vector3::z();
    let l = -p_marker_cam.normalize();
    UnitQuaternion::rotation_between(&n, &l).map_or_else(UnitQuaternion::identity, |r| r * r)
}

/// The line-of-sight frame of a tag at `p_marker_cam`: two unit vectors across the line
/// of sight and one along it (from the camera to the tag), as columns. The errors of
/// the table are in this frame: across it, the bearing; along it, the range.
pub fn line_of_sight_axes(p_marker_cam: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let l = p_marker_cam.normalize();
    let e1 = Vector3::y()
        .cross(&l)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    let e2 = l.cross(&e1);
    nalgebra::Matrix3::from_columns(&[e1, e2, l])
}

/// The angle between a tag's normal and its line of sight to the camera, rad.
pub fn view_angle(p_marker_cam: &Vector3<f64>, q_cam_marker: &UnitQuaternion<f64>) -> f64 {
    let n = q_cam_marker * Vector3::z();
    n.angle(&(-p_marker_cam))
}

/// The table, validated: a grid of sides × view angles.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseTable {
    sides: Vec<f64>,
    views: Vec<f64>,
    /// side-major: cells[i * views.len() + j].
    cells: Vec<PoseSigma>,
}

fn grid_axis(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

impl NoiseTable {
    /// Rows must be finite, sides > 0, view angles in [0, π/2], σ >= 0, flip in
    /// [0, 1], |depth_bias| < 0.5, and form a full grid sorted by side then angle.
    pub fn new(rows: &[Row]) -> Result<Self, String> {
        if rows.is_empty() {
            return Err("the noise table needs at least one row".into());
        }
        for (i, r) in rows.iter().enumerate() {
            let non_negative = [r.0, r.1, r.2, r.3, r.4, r.5];
            if !non_negative.iter().all(|x| x.is_finite() && *x >= 0.0)
                || r.0 <= 0.0
                || r.1 > std::f64::consts::FRAC_PI_2
                || r.5 > 1.0
                || !(r.6.is_finite() && r.6.abs() < 0.5)
            {
                return Err(format!(
                    "row {i}: side must be > 0, view in [0, pi/2], every std finite and \
                     >= 0, flip in [0, 1], |depth bias| < 0.5"
                ));
            }
        }
        let sides = grid_axis(rows.iter().map(|r| r.0));
        let views = grid_axis(rows.iter().map(|r| r.1));
        let mut cells = Vec::with_capacity(rows.len());
        for (k, r) in rows.iter().enumerate() {
            let (i, j) = (k / views.len(), k % views.len());
            if sides.get(i) != Some(&r.0) || views.get(j) != Some(&r.1) {
                return Err(format!(
                    "row {k}: the rows must list every side with every view angle \
                     ({} x {}), sorted by side then angle",
                    sides.len(),
                    views.len()
                ));
            }
            cells.push(PoseSigma {
                lateral: r.2,
                depth: r.3,
                attitude: r.4,
                flip: r.5,
                depth_bias: r.6,
            });
        }
        if cells.len() != sides.len() * views.len() {
            return Err(format!(
                "{} rows for {} sides x {} view angles",
                rows.len(),
                sides.len(),
                views.len()
            ));
        }
        Ok(Self {
            sides,
            views,
            cells,
        })
    }

    /// The statistics for a tag of apparent side `side` px seen at `view` rad.
    pub fn sigma(&self, side: f64, view: f64) -> PoseSigma {
        let (i, ti) = bracket(&self.sides, side);
        let (j, tj) = bracket(&self.views, view);
        let nv = self.views.len();
        let cell = |a: usize, b: usize| self.cells.get(a * nv + b).copied().unwrap_or_default();
        let (i1, j1) = ((i + 1).min(self.sides.len() - 1), (j + 1).min(nv - 1));
        let lo = cell(i, j).lerp(&cell(i, j1), tj);
        let hi = cell(i1, j).lerp(&cell(i1, j1), tj);
        lo.lerp(&hi, ti)
    }
}

/// Index of the grid interval holding `x` and the fraction within it (held at the ends,
/// NaN at the start).
fn bracket(axis: &[f64], x: f64) -> (usize, f64) {
    let n = axis.len();
    match (axis.first(), axis.last()) {
        (Some(first), Some(last)) if n > 1 => {
            if x.is_nan() || x <= *first {
                return (0, 0.0);
            }
            if x >= *last {
                return (n - 1, 0.0);
            }
            let i = axis.partition_point(|a| *a <= x).saturating_sub(1);
            match (axis.get(i), axis.get(i + 1)) {
                (Some(a), Some(b)) => (i, (x - a) / (b - a)),
                _ => (n - 1, 0.0),
            }
        }
        _ => (0, 0.0),
    }
}

impl Default for NoiseTable {
    fn default() -> Self {
        let rows: Vec<Row> = ron::from_str(DEFAULT_NOISE_TABLE).unwrap_or_default();
        Self::new(&rows).unwrap_or(Self {
            sides: vec![1.0],
            views: vec![0.0],
            cells: vec![PoseSigma::default()],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_parses_and_interpolates() {
        let rows: Vec<Row> = ron::from_str(DEFAULT_NOISE_TABLE).unwrap();
        let t = NoiseTable::new(&rows).unwrap();
        assert_eq!(t, NoiseTable::default());
        assert!(
            t.sides.len() >= 6 && t.views.len() >= 3,
            "{:?} {:?}",
            t.sides,
            t.views
        );
        let nv = t.views.len();
        // at a grid point: that row
        let r = rows[2 * nv + 1];
        assert_eq!(t.sigma(r.0, r.1).lateral, r.2);
        // half way between two sides at one angle, and between two angles at one side
        let (a, b) = (rows[3 * nv], rows[4 * nv]);
        let s = t.sigma((a.0 + b.0) / 2.0, a.1);
        assert!((s.depth - (a.3 + b.3) / 2.0).abs() < 1e-15);
        let (c, d) = (rows[3 * nv], rows[3 * nv + 1]);
        let s = t.sigma(c.0, (c.1 + d.1) / 2.0);
        assert!((s.attitude - (c.4 + d.4) / 2.0).abs() < 1e-15);
        // bilinear at the centre of a cell: the mean of its four corners
        let (e, f) = (rows[3 * nv + 1], rows[4 * nv + 1]);
        let s = t.sigma((c.0 + f.0) / 2.0, (c.1 + f.1) / 2.0);
        let want = (c.5 + d.5 + b.5 + f.5) / 4.0;
        assert!((s.flip - want).abs() < 1e-12, "{} {want} {e:?}", s.flip);
        // held outside, NaN at the start
        assert_eq!(t.sigma(1.0, 0.0), t.sigma(rows[0].0, rows[0].1));
        assert_eq!(t.sigma(f64::NAN, f64::NAN), t.sigma(rows[0].0, rows[0].1));
        let last = rows[rows.len() - 1];
        assert_eq!(t.sigma(1e4, 1.5).depth_bias, last.6);
        // smaller tags are noisier, in range most
        assert!(t.sigma(15.0, 0.3).lateral > 5.0 * t.sigma(60.0, 0.3).lateral);
        assert!(t.sigma(15.0, 0.3).depth > 10.0 * t.sigma(60.0, 0.3).depth);
        // a small tag seen face-on has a worse attitude than seen obliquely
        assert!(t.sigma(18.4, 0.0).attitude > 2.0 * t.sigma(18.4, 0.7).attitude);
    }

    #[test]
    fn rejects_bad_tables() {
        let ok = (10.0, 0.0, 1e-3, 1e-3, 1e-3, 0.1, -1e-3);
        assert!(NoiseTable::new(&[ok]).is_ok());
        let g = |s: f64, v: f64| (s, v, 1e-3, 1e-3, 1e-3, 0.1, 0.0);
        assert!(NoiseTable::new(&[g(10.0, 0.0), g(10.0, 0.3), g(20.0, 0.0), g(20.0, 0.3)]).is_ok());
        // not a grid, or not sorted
        assert!(NoiseTable::new(&[g(10.0, 0.0), g(10.0, 0.3), g(20.0, 0.0)]).is_err());
        assert!(NoiseTable::new(&[g(10.0, 0.3), g(10.0, 0.0)]).is_err());
        assert!(NoiseTable::new(&[ok, ok]).is_err());
        assert!(NoiseTable::new(&[]).is_err());
        let bad = [
            (10.0, 0.0, -1e-3, 1e-3, 1e-3, 0.0, 0.0),
            (0.0, 0.0, 1e-3, 1e-3, 1e-3, 0.0, 0.0),
            (10.0, 2.0, 1e-3, 1e-3, 1e-3, 0.0, 0.0),
            (10.0, 0.0, f64::NAN, 1e-3, 1e-3, 0.0, 0.0),
            (10.0, 0.0, 1e-3, 1e-3, 1e-3, 1.5, 0.0),
            (10.0, 0.0, 1e-3, 1e-3, 1e-3, 0.0, f64::NAN),
        ];
        for b in bad {
            assert!(NoiseTable::new(&[b]).is_err(), "{b:?}");
        }
    }

    #[test]
    fn flip_mirrors_the_normal_about_the_line_of_sight() {
        // a tag 4 m ahead, turned 0.3 rad about the camera's y axis: its normal points
        // back at the camera but 0.3 rad off; the flip turns it 0.3 rad the other way
        let p = Vector3::new(0.0, 0.0, 4.0);
        let q_face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3) * q_face;
        assert!((view_angle(&p, &q) - 0.3).abs() < 1e-12);
        let f = flip_ambiguity(&p, &q) * q;
        let n = f * Vector3::z();
        let want = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.3)
            * Vector3::new(0.0, 0.0, -1.0);
        assert!((n - want).norm() < 1e-12, "{n}");
        // face-on: no ambiguity
        assert!(flip_ambiguity(&p, &q_face).angle() < 1e-12);
        assert!(view_angle(&p, &q_face).abs() < 1e-12);
        // the flipped normal keeps its angle to the line of sight
        assert!((view_angle(&p, &f) - 0.3).abs() < 1e-12);
    }
}
