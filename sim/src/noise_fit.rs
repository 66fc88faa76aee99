//! The noise model of the modelled-detection path (`marker_camera`, sim/src/marker_camera.rs)
//! fitted to what the rendered path measures: `camera_render` frames of one tag at
//! random known poses, through `marker_detector` with its defaults.
//!
//! A tag's pose error depends on how many pixels it covers and on the angle θ at which
//! it is seen, so the model is a table indexed by the apparent side `s = ρ · size / z^c`
//! (px), whatever the tag's size or distance d, and by θ (rad). Position errors are
//! taken in the tag's line-of-sight frame
//! (`crate::noise_table::line_of_sight_axes`): across the line of sight (the
//! bearing, tiny: the tag's centre is well defined) σ = d · `lateral`, along it (the
//! range, from the apparent size) σ = d · `depth` about a bias d · `depth_bias`; each
//! attitude component (rotation vector of q_true⁻¹ q_meas, marker frame) σ =
//! `attitude`. Camera axes would mix the two for a tag off the optical axis. Each cell
//! is estimated from the detections whose side and angle fall in it as `σ = 1.4826 ·
//! median(|e − median|)` of the normalised errors (the MAD estimator of a normal): the
//! pose-ambiguity flips of small tags do not inflate it. Those flips are counted
//! instead: a detection is flipped when its attitude is nearer the truth mirrored
//! about the line of sight (the other solution of the planar ambiguity that IPPE
//! resolves by reprojection error) than the truth; its attitude error is then measured
//! from the mirrored truth. `flip` is their fraction per cell. `min_pixels` is the side
//! below which fewer than half of the tags are found.
//!
//! The range has a bias for small tags (`depth_bias`, the median per cell): tags of
//! 18 px look 0.6 % closer than they are. It comes with the lens blur
//! (`camera_render`'s 3x3 binomial; without blur 0.1 %) on edges slanted to the pixel
//! grid: the black border of a tag36h11 is one cell (2 px at that size) wide, and
//! blurred it is never fully black, which pulls the dark-to-light transition outwards.
//! The AprilTag library's own edge refinement shows it too; a real lens would.
//!
//! `dart vision-fit` prints the fitted table as the RON of `marker_camera`'s
//! `noise_table` parameter; docs/vision.md has the figures.

use crate::camera_render::{WorldTag, tag_in_camera};
use crate::noise_table::{flip_ambiguity, line_of_sight_axes, view_angle};
use crate::scene::{look_at, render_tag};
use dart_blocks::camera_model::CameraModel;
use dart_vision::detect::DetectorConfig;
use dart_vision::detector::MarkerDetector;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One rendered frame of one tag at a known pose.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Distance from the camera to the tag centre, m.
    pub d: f64,
    /// Apparent side of the tag, px (`fx · size / z^c`).
    pub side_px: f64,
    /// Angle between the tag's normal and the line of sight, rad.
    pub view: f64,
    pub found: bool,
    /// Position error p_meas − p_true in the camera frame, m (zero when not found).
    pub e_cam: Vector3<f64>,
    /// The same in the line-of-sight frame (two bearing components, then the range).
    pub e_los: Vector3<f64>,
    /// Attitude error, rotation vector of q_true⁻¹ q_meas (marker frame), rad (zero
    /// when not found); for a flipped solution, the error from the flipped truth.
    pub e_att: Vector3<f64>,
    /// The solver returned the other solution of the planar ambiguity: the measured
    /// attitude is nearer the truth mirrored about the line of sight
    /// ([`crate::noise_table::flip_ambiguity`]) than the truth.
    pub flipped: bool,
}

/// Renders and detects `n` frames of a `size` m tag at random poses: distance uniform
/// in `[d_min, d_max]`, the tag turned up to ±0.5 rad and seen from up to ±0.3 rad
/// aside and ±0.2 rad above or below (view angles 0 to 0.9 rad), anywhere within ±19°
/// of the optical axis, camera rolled up to ±0.2 rad, sensor noise σ `noise` grey
/// levels.
pub fn measure(
    n: usize,
    seed: u64,
    camera: CameraModel,
    size: f64,
    (d_min, d_max): (f64, f64),
    noise: f32,
) -> Result<Vec<Sample>, String> {
    let mut det = MarkerDetector::new(&DetectorConfig::default(), camera, size, vec![], vec![])?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let d = rng.random_range(d_min..d_max);
        let tag = WorldTag {
            id: 7,
            size,
            p_fixed: (0.0, 0.0, 0.0),
            psi: rng.random_range(-0.5..0.5),
        };
        let (az, el): (f64, f64) = (rng.random_range(-0.3..0.3), rng.random_range(-0.2..0.2));
        let p_cam = Vector3::new(
            d * libm::sin(az) * libm::cos(el),
            d * libm::sin(el),
            d * libm::cos(az) * libm::cos(el),
        );
        let off = Vector3::new(
            rng.random_range(-0.35..0.35),
            rng.random_range(-0.35..0.35),
            0.0,
        );
        let pose = look_at(p_cam, off * d, rng.random_range(-0.2..0.2));
        let (frame, _, t, q) = render_tag(camera, tag, &pose, noise, seed ^ i as u64);
        let (q_cam_tag, _) = tag_in_camera(&tag, &pose);
        debug_assert!((q_cam_tag.angle_to(&q)).abs() < 1e-12);
        let side_px = camera.rho_x * size / t.z;
        let view = view_angle(&t, &q);
        let m = det.process(&frame).and_then(|(m, _)| m.find(7).copied());
        out.push(match m {
            Some(m) => {
                let q_flip = flip_ambiguity(&t, &q) * q;
                let e = (q.inverse() * m.q_cam_marker).scaled_axis();
                let e_flip = (q_flip.inverse() * m.q_cam_marker).scaled_axis();
                let flipped = e_flip.norm() < e.norm();
                Sample {
                    d: t.norm(),
                    side_px,
                    view,
                    found: true,
                    e_cam: m.p_marker_cam - t,
                    e_los: line_of_sight_axes(&t).transpose() * (m.p_marker_cam - t),
                    e_att: if flipped { e_flip } else { e },
                    flipped,
                }
            }
            None => Sample {
                d: t.norm(),
                side_px,
                view,
                found: false,
                e_cam: Vector3::zeros(),
                e_los: Vector3::zeros(),
                e_att: Vector3::zeros(),
                flipped: false,
            },
        });
    }
    Ok(out)
}

/// One row of the noise table of `marker_camera`: errors of the tags whose apparent
/// side and view angle fall in one cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseRow {
    /// Centre of the side bin (geometric mean of its edges), px.
    pub side_px: f64,
    /// Centre of the view-angle bin, rad.
    pub view: f64,
    pub found: usize,
    pub frames: usize,
    /// σ of the errors across the line of sight over the distance (bearing), rad.
    pub lateral: f64,
    /// σ of the error along the line of sight (range) over the distance, about its median.
    pub depth: f64,
    /// σ of each attitude error component, rad.
    pub attitude: f64,
    /// Fraction of the detections that are flipped (planar pose ambiguity).
    pub flip: f64,
    /// Median of the range error over the distance (negative: the tag looks closer).
    pub depth_bias: f64,
}

/// The fitted `marker_camera` parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseFit {
    /// The grid of rows, by side then view angle (cells with fewer than
    /// [`MIN_CELL`] detections copy the nearest view angle of their side; sides
    /// without any such cell are left out).
    pub table: Vec<NoiseRow>,
    /// Apparent side (px) at which half of the tags are found.
    pub min_pixels: f64,
    /// Detections used.
    pub found: usize,
}

impl NoiseFit {
    /// The table as the RON of `marker_camera`'s `noise_table` parameter.
    pub fn table_ron(&self) -> String {
        let rows: Vec<String> = self
            .table
            .iter()
            .map(|r| {
                format!(
                    "({:.1}, {:.3}, {:.3e}, {:.3e}, {:.3e}, {:.3}, {:.2e})",
                    r.side_px, r.view, r.lateral, r.depth, r.attitude, r.flip, r.depth_bias
                )
            })
            .collect();
        format!("[{}]", rows.join(", "))
    }
}

/// Default bin edges of the apparent side, px (660x660, ρ 500: a 0.16 m tag is 80 px
/// at 1 m, 13 px at 6 m).
pub const SIDE_EDGES: &[f64] = &[10.0, 14.0, 17.0, 20.0, 25.0, 32.0, 45.0, 70.0, 120.0];

/// Bin edges of the view angle, rad.
pub const VIEW_EDGES: &[f64] = &[0.0, 0.12, 0.3, 0.5, 0.9];

/// Fewest detections a cell is estimated from.
pub const MIN_CELL: usize = 8;

/// The median (NaN when empty); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// MAD estimate of the std of zero-mean normal data.
pub fn robust_sigma(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    for x in v.iter_mut() {
        *x = x.abs();
    }
    v.sort_by(f64::total_cmp);
    1.4826 * v[v.len() / 2]
}

/// The statistics of the samples that fall in one cell.
fn cell(inb: &[&Sample], side_px: f64, view: f64) -> NoiseRow {
    let f: Vec<&&Sample> = inb.iter().filter(|s| s.found).collect();
    let mut lat: Vec<f64> = f
        .iter()
        .flat_map(|s| [s.e_los.x / s.d, s.e_los.y / s.d])
        .collect();
    let mut depth: Vec<f64> = f.iter().map(|s| s.e_los.z / s.d).collect();
    let depth_bias = median(&mut depth);
    for x in &mut depth {
        *x -= depth_bias;
    }
    let mut att: Vec<f64> = f
        .iter()
        .flat_map(|s| [s.e_att.x, s.e_att.y, s.e_att.z])
        .collect();
    let flips = f.iter().filter(|s| s.flipped).count();
    NoiseRow {
        side_px,
        view,
        found: f.len(),
        frames: inb.len(),
        lateral: robust_sigma(&mut lat),
        depth: robust_sigma(&mut depth),
        attitude: robust_sigma(&mut att),
        flip: flips as f64 / f.len().max(1) as f64,
        depth_bias,
    }
}

/// Errors normalised by the distance, binned by apparent side and view angle (see the
/// module doc): every cell, side-major.
pub fn table(samples: &[Sample], sides: &[f64], views: &[f64]) -> Vec<NoiseRow> {
    let mut rows = Vec::new();
    for e in sides.windows(2) {
        for v in views.windows(2) {
            let inb: Vec<&Sample> = samples
                .iter()
                .filter(|s| {
                    s.side_px >= e[0] && s.side_px < e[1] && s.view >= v[0] && s.view < v[1]
                })
                .collect();
            rows.push(cell(&inb, (e[0] * e[1]).sqrt(), (v[0] + v[1]) / 2.0));
        }
    }
    rows
}

/// Fits the model to the samples (see the module doc).
pub fn fit(samples: &[Sample]) -> NoiseFit {
    let all = table(samples, SIDE_EDGES, VIEW_EDGES);
    let nv = VIEW_EDGES.len() - 1;
    let mut grid = Vec::new();
    for side in all.chunks(nv) {
        let good: Vec<&NoiseRow> = side.iter().filter(|r| r.found >= MIN_CELL).collect();
        if good.is_empty() {
            continue;
        }
        for r in side {
            let src = good
                .iter()
                .min_by(|a, b| (a.view - r.view).abs().total_cmp(&(b.view - r.view).abs()))
                .map_or(*r, |g| **g);
            grid.push(NoiseRow {
                view: r.view,
                found: r.found,
                frames: r.frames,
                ..src
            });
        }
    }
    NoiseFit {
        table: grid,
        min_pixels: half_detection_side(samples),
        found: samples.iter().filter(|s| s.found).count(),
    }
}

/// The apparent side where the detection rate crosses 1/2: with the samples sorted by
/// side, the side just above the last window of 20 samples in which fewer than half
/// were found.
fn half_detection_side(samples: &[Sample]) -> f64 {
    let mut v: Vec<(f64, bool)> = samples.iter().map(|s| (s.side_px, s.found)).collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    const W: usize = 20;
    let mut side = v.first().map_or(f64::NAN, |s| s.0);
    for (i, w) in v.windows(W).enumerate() {
        if w.iter().filter(|s| s.1).count() * 2 < W {
            side = v.get(i + W / 2).map_or(f64::INFINITY, |s| s.0);
        }
    }
    side
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise_table::NoiseTable;

    #[test]
    fn robust_sigma_ignores_a_few_outliers() {
        // symmetric data whose quartiles are those of N(0, 2²) (±0.6745 σ): a logistic
        // quantile scaled so (s ln 3 = 0.6745 · 2); the MAD only sees the quartiles
        let scale = 0.6745 * 2.0 / libm::log(3f64);
        let mut v: Vec<f64> = (1..200)
            .map(|i| {
                let p = f64::from(i) / 200.0;
                scale * libm::log(p / (1.0 - p))
            })
            .collect();
        let clean = robust_sigma(&mut v.clone());
        v.extend([1e3; 10]);
        let dirty = robust_sigma(&mut v);
        assert!((clean - 2.0).abs() < 0.15, "{clean}");
        assert!((dirty - clean).abs() < 0.2, "{dirty} vs {clean}");
    }

    /// The table shipped as marker_camera's default is what the rendered path measures:
    /// a fresh fit (other seed, fewer frames) agrees cell by cell within its sampling
    /// error. Fails when the detector, the renderer or the model changes without a refit
    /// (`dart vision-fit`).
    #[test]
    fn shipped_noise_table_matches_a_fresh_fit() {
        let camera = CameraModel {
            k_ud: 0.1,
            ..CameraModel::default()
        };
        let samples = measure(3000, 7, camera, 0.16, (0.7, 7.0), 2.0).unwrap();
        let fresh = fit(&samples);
        let shipped = NoiseTable::default();
        let mut compared = 0;
        for r in fresh.table.iter().filter(|r| r.found >= 80) {
            let s = shipped.sigma(r.side_px, r.view);
            let ratio = |a: f64, b: f64| a / b;
            for (name, a, b) in [
                ("lateral", r.lateral, s.lateral),
                ("depth", r.depth, s.depth),
                ("attitude", r.attitude, s.attitude),
            ] {
                let q = ratio(a, b);
                assert!((0.6..1.6).contains(&q), "{name} at {r:?}: shipped {b}");
            }
            assert!(
                (r.flip - s.flip).abs() < 0.12,
                "flip at {r:?}: shipped {}",
                s.flip
            );
            assert!(
                (r.depth_bias - s.depth_bias).abs() < 3e-3,
                "bias at {r:?}: shipped {}",
                s.depth_bias
            );
            compared += 1;
        }
        assert!(compared >= 12, "{compared} cells");
        assert!(
            (fresh.min_pixels - 14.1).abs() < 1.5,
            "{}",
            fresh.min_pixels
        );
    }
}
