//! The noise model of the modelled-detection path (`marker_camera`, blocks/src/sim)
//! fitted to what the rendered path measures: `camera_render` frames of one tag at
//! random known poses, through `marker_detector` with its defaults.
//!
//! A tag's pose error depends on how many pixels it covers, so the model is a table
//! indexed by the apparent side `s = ρ · size / z^c` (px), whatever the tag's size or
//! distance d: the lateral errors (x^c, y^c) have σ = d · `lateral`(s) (an angle),
//! the depth error (z^c) σ = d · `depth`(s), each attitude component (rotation vector
//! of q_true⁻¹ q_meas, marker frame) σ = `attitude`(s). Each row is estimated from the
//! detections whose side falls in its bin as `σ = 1.4826 · median(|e|)` of the
//! normalised errors, the MAD estimator of a zero-mean normal: the few pose-ambiguity
//! flips of small tags do not inflate it. Those flips are counted instead: a detection
//! is flipped when its attitude is nearer the truth mirrored about the line of sight
//! (the other solution of the planar ambiguity that IPPE resolves by reprojection
//! error) than the truth; its attitude error is then measured from the mirrored truth.
//! `flip` is their fraction per bin.
//! `min_pixels` is the side below which fewer than half of the tags are found.
//!
//! `dart vision-fit` prints the fitted table as the RON of `marker_camera`'s
//! `noise_table` parameter; docs/vision.md has the figures.

use crate::detect::DetectorConfig;
use crate::detector::MarkerDetector;
use crate::render::{WorldTag, tag_in_camera};
use crate::testutil::{look_at, render_tag};
use dart_blocks::camera_model::CameraModel;
use dart_blocks::sim::noise_table::flip_ambiguity;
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
    pub found: bool,
    /// Position error p_meas − p_true in the camera frame, m (zero when not found).
    pub e_cam: Vector3<f64>,
    /// Attitude error, rotation vector of q_true⁻¹ q_meas (marker frame), rad (zero
    /// when not found); for a flipped solution, the error from the flipped truth.
    pub e_att: Vector3<f64>,
    /// The solver returned the other solution of the planar ambiguity: the measured
    /// attitude is nearer the truth mirrored about the line of sight
    /// ([`dart_blocks::sim::noise_table::flip_ambiguity`]) than the truth.
    pub flipped: bool,
}

/// Renders and detects `n` frames of a `size` m tag at random poses: distance uniform
/// in `[d_min, d_max]`, seen up to 0.6 rad off its normal, anywhere within ±19° of the
/// optical axis, camera rolled up to ±0.2 rad, sensor noise σ `noise` grey levels.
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
            psi: rng.random_range(-0.3..0.3),
        };
        let (az, el): (f64, f64) = (rng.random_range(-0.3..0.3), rng.random_range(-0.2..0.2));
        let p_cam = Vector3::new(
            d * az.sin() * el.cos(),
            d * el.sin(),
            d * az.cos() * el.cos(),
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
                    found: true,
                    e_cam: m.p_marker_cam - t,
                    e_att: if flipped { e_flip } else { e },
                    flipped,
                }
            }
            None => Sample {
                d: t.norm(),
                side_px,
                found: false,
                e_cam: Vector3::zeros(),
                e_att: Vector3::zeros(),
                flipped: false,
            },
        });
    }
    Ok(out)
}

/// One row of the noise table of `marker_camera`: errors of the tags whose apparent
/// side falls in one bin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseRow {
    /// Centre of the bin (geometric mean of its edges), px.
    pub side_px: f64,
    pub found: usize,
    pub frames: usize,
    /// σ of the lateral errors (x^c, y^c) over the distance, rad.
    pub lateral: f64,
    /// σ of the depth error (z^c) over the distance.
    pub depth: f64,
    /// σ of each attitude error component, rad.
    pub attitude: f64,
    /// Fraction of the detections that are flipped (planar pose ambiguity).
    pub flip: f64,
}

/// The fitted `marker_camera` parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseFit {
    /// Rows with at least 10 detections, by apparent side.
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
                    "({:.1}, {:.3e}, {:.3e}, {:.3e}, {:.3})",
                    r.side_px, r.lateral, r.depth, r.attitude, r.flip
                )
            })
            .collect();
        format!("[{}]", rows.join(", "))
    }
}

/// Default bin edges of the apparent side, px (660x660, ρ 500: a 0.16 m tag is 80 px
/// at 1 m, 13 px at 6 m).
pub const SIDE_EDGES: &[f64] = &[10.0, 14.0, 17.0, 20.0, 25.0, 32.0, 45.0, 70.0, 120.0];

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

/// Errors normalised by the distance, binned by apparent side (see the module doc).
pub fn table(samples: &[Sample], edges: &[f64]) -> Vec<NoiseRow> {
    edges
        .windows(2)
        .map(|e| {
            let inb: Vec<&Sample> = samples
                .iter()
                .filter(|s| s.side_px >= e[0] && s.side_px < e[1])
                .collect();
            let f: Vec<&&Sample> = inb.iter().filter(|s| s.found).collect();
            let mut lat: Vec<f64> = f
                .iter()
                .flat_map(|s| [s.e_cam.x / s.d, s.e_cam.y / s.d])
                .collect();
            let mut depth: Vec<f64> = f.iter().map(|s| s.e_cam.z / s.d).collect();
            let mut att: Vec<f64> = f
                .iter()
                .flat_map(|s| [s.e_att.x, s.e_att.y, s.e_att.z])
                .collect();
            let flips = f.iter().filter(|s| s.flipped).count();
            NoiseRow {
                side_px: (e[0] * e[1]).sqrt(),
                found: f.len(),
                frames: inb.len(),
                lateral: robust_sigma(&mut lat),
                depth: robust_sigma(&mut depth),
                attitude: robust_sigma(&mut att),
                flip: flips as f64 / f.len().max(1) as f64,
            }
        })
        .collect()
}

/// Fits the model to the samples (see the module doc).
pub fn fit(samples: &[Sample]) -> NoiseFit {
    NoiseFit {
        table: table(samples, SIDE_EDGES)
            .into_iter()
            .filter(|r| r.found >= 10)
            .collect(),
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
