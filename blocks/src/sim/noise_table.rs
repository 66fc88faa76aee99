//! The pose-error model of the simulated vision (`marker_camera`): standard deviations
//! as a function of the tag's apparent side `s = fx · size / z^c` (px), the quantity
//! the corner accuracy of a detector depends on, whatever the tag's size and distance.
//!
//! A row `(s, lateral, depth, attitude, flip)` gives, for a tag at distance d = |Q^c|:
//! σ of x^c and y^c = d · lateral (an angle, rad), σ of z^c = d · depth (relative),
//! σ of each attitude component = attitude (rad, rotation vector in the marker frame),
//! and the probability `flip` that the attitude is the other solution of the planar
//! pose ambiguity ([`flip_ambiguity`]: a small tag seen nearly face-on looks almost
//! the same tilted either way about the line of sight, and the solver picks the wrong
//! one). Between rows the values are interpolated linearly in s; outside they are held
//! at the first or last row.
//!
//! The default table is fitted to the rendered path (`camera_render` →
//! `marker_detector` with its defaults, 660x660, ρ 500 px, k_ud 0.1, noise σ 2 grey
//! levels), by `dart vision-fit` (vision/src/noise_fit.rs, docs/vision.md). The thesis's
//! one real-system figure, 4.2 mm std of the altitude at 4 m with a 0.16 m tag (4.6.1),
//! is 1.05e-3 rad at s = 20 px: this table gives 0.96e-3 there (4000 rendered frames,
//! seed 1).

use nalgebra::{UnitQuaternion, Vector3};

/// `(side px, lateral rad, depth relative, attitude rad, flip probability)` rows, by
/// increasing side.
pub const DEFAULT_NOISE_TABLE: &str = "[(11.8, 1.903e-3, 1.321e-2, 2.919e-2, 0.463), (15.4, 2.021e-3, 1.291e-2, 2.162e-2, 0.376), (18.4, 1.244e-3, 8.553e-3, 1.399e-2, 0.283), (22.4, 5.290e-4, 3.908e-3, 7.392e-3, 0.120), (28.3, 1.855e-4, 1.356e-3, 4.669e-3, 0.049), (37.9, 9.052e-5, 6.565e-4, 2.828e-3, 0.027), (56.1, 4.951e-5, 3.090e-4, 1.579e-3, 0.010), (91.7, 3.528e-5, 1.921e-4, 8.612e-4, 0.006)]";

/// One row: (side px, lateral rad, depth relative, attitude rad, flip probability).
pub type Row = (f64, f64, f64, f64, f64);

/// Standard deviations of one detection.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseSigma {
    /// x^c and y^c error over the distance, rad.
    pub lateral: f64,
    /// z^c error over the distance.
    pub depth: f64,
    /// Per attitude component, rad.
    pub attitude: f64,
    /// Probability of the flipped solution.
    pub flip: f64,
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

/// The table, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseTable {
    rows: Vec<(f64, PoseSigma)>,
}

impl NoiseTable {
    /// Rows must be finite, the sides strictly increasing and positive, the σ >= 0.
    pub fn new(rows: &[Row]) -> Result<Self, String> {
        if rows.is_empty() {
            return Err("the noise table needs at least one row".into());
        }
        for (i, r) in rows.iter().enumerate() {
            let all = [r.0, r.1, r.2, r.3, r.4];
            if !all.iter().all(|x| x.is_finite() && *x >= 0.0) || r.0 <= 0.0 || r.4 > 1.0 {
                return Err(format!(
                    "row {i}: side must be > 0, every std finite and >= 0, flip in [0, 1]"
                ));
            }
            if i > 0 && rows.get(i - 1).is_some_and(|p| p.0 >= r.0) {
                return Err(format!("row {i}: sides must increase"));
            }
        }
        let rows = rows
            .iter()
            .map(|r| {
                (
                    r.0,
                    PoseSigma {
                        lateral: r.1,
                        depth: r.2,
                        attitude: r.3,
                        flip: r.4,
                    },
                )
            })
            .collect();
        Ok(Self { rows })
    }

    /// The σ for a tag of apparent side `side` px.
    pub fn sigma(&self, side: f64) -> PoseSigma {
        let (Some(first), Some(last)) = (self.rows.first(), self.rows.last()) else {
            return PoseSigma::default();
        };
        if side.is_nan() || side <= first.0 {
            return first.1;
        }
        if side >= last.0 {
            return last.1;
        }
        for w in self.rows.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if side < b.0 {
                let t = (side - a.0) / (b.0 - a.0);
                let lerp = |x: f64, y: f64| x + t * (y - x);
                return PoseSigma {
                    lateral: lerp(a.1.lateral, b.1.lateral),
                    depth: lerp(a.1.depth, b.1.depth),
                    attitude: lerp(a.1.attitude, b.1.attitude),
                    flip: lerp(a.1.flip, b.1.flip),
                };
            }
        }
        last.1
    }
}

impl Default for NoiseTable {
    fn default() -> Self {
        let rows: Vec<Row> = ron::from_str(DEFAULT_NOISE_TABLE).unwrap_or_default();
        Self::new(&rows).unwrap_or(Self {
            rows: vec![(1.0, PoseSigma::default())],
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
        // at a row: that row
        assert_eq!(t.sigma(rows[2].0).lateral, rows[2].1);
        // half way between rows 3 and 4
        let mid = (rows[3].0 + rows[4].0) / 2.0;
        let s = t.sigma(mid);
        assert!((s.depth - (rows[3].2 + rows[4].2) / 2.0).abs() < 1e-15);
        // held outside
        assert_eq!(t.sigma(1.0), t.sigma(rows[0].0));
        assert_eq!(t.sigma(1e4).attitude, rows[7].3);
        assert_eq!(t.sigma(1e4).flip, rows[7].4);
        assert_eq!(t.sigma(f64::NAN), t.sigma(rows[0].0));
        // smaller tags are noisier
        assert!(t.sigma(15.0).lateral > 10.0 * t.sigma(60.0).lateral);
    }

    #[test]
    fn rejects_bad_tables() {
        let ok = (10.0, 1e-3, 1e-3, 1e-3, 0.1);
        assert!(NoiseTable::new(&[ok]).is_ok());
        assert!(NoiseTable::new(&[]).is_err());
        assert!(NoiseTable::new(&[ok, ok]).is_err());
        assert!(NoiseTable::new(&[(10.0, -1e-3, 1e-3, 1e-3, 0.0)]).is_err());
        assert!(NoiseTable::new(&[(0.0, 1e-3, 1e-3, 1e-3, 0.0)]).is_err());
        assert!(NoiseTable::new(&[(10.0, f64::NAN, 1e-3, 1e-3, 0.0)]).is_err());
        assert!(NoiseTable::new(&[(10.0, 1e-3, 1e-3, 1e-3, 1.5)]).is_err());
    }

    #[test]
    fn flip_mirrors_the_normal_about_the_line_of_sight() {
        // a tag 4 m ahead, turned 0.3 rad about the camera's y axis: its normal points
        // back at the camera but 0.3 rad off; the flip turns it 0.3 rad the other way
        let p = Vector3::new(0.0, 0.0, 4.0);
        let q_face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3) * q_face;
        let f = flip_ambiguity(&p, &q) * q;
        let n = f * Vector3::z();
        let want = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.3)
            * Vector3::new(0.0, 0.0, -1.0);
        assert!((n - want).norm() < 1e-12, "{n}");
        // face-on: no ambiguity
        assert!(flip_ambiguity(&p, &q_face).angle() < 1e-12);
        // the flipped normal keeps its angle to the line of sight
        let l = -p.normalize();
        let n0 = q * Vector3::z();
        assert!((n.dot(&l) - n0.dot(&l)).abs() < 1e-12);
    }
}
