//! The thesis-style tracking figures of a simulated mission (4.22, tables of 4.6.2
//! and 5.8): corrected sample standard deviation of the error per axis (x horizontal,
//! y altitude, z distance, yaw), for the estimate and for the truth against the
//! set-point, and the estimator's RMS error against the truth.

use dart_framework::Tick;
use dart_framework::exec::Observer;
use dart_framework::msg::frames::{heading_fixed, wrap_pi};
use dart_framework::msg::{AnySlot, BodyState, LeafValue, MissionStatus, Pose, Setpoint, Slot};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Corrected sample standard deviation (4.22): sqrt(Σ(ε − ε̄)² / (N − 1)).
pub fn sample_std(xs: &[f64]) -> f64 {
    let n = xs.len();
    if n < 2 {
        return f64::NAN;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    (xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64).sqrt()
}

/// One sample of the run, in the fixed frame.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub t: f64,
    pub truth: Vector3<f64>,
    pub truth_psi: f64,
    pub estimate: Vector3<f64>,
    pub estimate_psi: f64,
    pub setpoint: Vector3<f64>,
    pub setpoint_psi: f64,
    pub estimate_valid: bool,
}

/// Which channels hold truth, estimate, set-point and mission status.
#[derive(Clone, Copy, Debug)]
pub struct Channels {
    pub truth: usize,
    pub estimate: usize,
    pub setpoint: usize,
    pub status: Option<usize>,
}

/// Watches the run and samples at every estimate publication.
pub struct Tracker {
    ch: Channels,
    base_hz: u64,
    truth: Option<(Vector3<f64>, f64)>,
    setpoint: Option<Setpoint>,
    pub status: MissionStatus,
    /// Gate ids in the order they were crossed.
    pub crossed: Vec<u32>,
    pub samples: Vec<Sample>,
    /// Logical time at which the mission reported complete.
    pub complete_at: Option<f64>,
}

impl Tracker {
    pub fn new(ch: Channels, base_hz: u64) -> Self {
        Self {
            ch,
            base_hz,
            truth: None,
            setpoint: None,
            status: MissionStatus::default(),
            crossed: Vec::new(),
            samples: Vec::new(),
            complete_at: None,
        }
    }

    fn truth_of(slot: &dyn AnySlot) -> Option<(Vector3<f64>, f64)> {
        if let Some(b) = slot.as_any().downcast_ref::<Slot<BodyState>>() {
            return Some((b.value.p_fixed, heading_fixed(&b.value.q_fixed_body)));
        }
        if let Some(p) = slot.as_any().downcast_ref::<Slot<Pose>>() {
            return Some((p.value.p_fixed, p.value.psi));
        }
        // any message with `p_fixed` and `q_fixed_body` fields (the plant's state)
        let leaves = slot.leaves();
        let get = |n: &str| {
            leaves
                .iter()
                .find(|(k, _)| k == n)
                .and_then(|(_, v)| match v {
                    LeafValue::Float(f) => Some(*f),
                    _ => None,
                })
        };
        let p = Vector3::new(get("p_fixed.x")?, get("p_fixed.y")?, get("p_fixed.z")?);
        let q = Quaternion::new(
            get("q_fixed_body.w")?,
            get("q_fixed_body.x")?,
            get("q_fixed_body.y")?,
            get("q_fixed_body.z")?,
        );
        Some((p, heading_fixed(&UnitQuaternion::from_quaternion(q))))
    }
}

impl Observer for Tracker {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let t = tick as f64 / self.base_hz as f64;
        if ch == self.ch.truth {
            self.truth = Self::truth_of(slot);
        }
        if ch == self.ch.setpoint {
            self.setpoint = slot
                .as_any()
                .downcast_ref::<Slot<Setpoint>>()
                .map(|s| s.value);
        }
        if Some(ch) == self.ch.status
            && let Some(s) = slot.as_any().downcast_ref::<Slot<MissionStatus>>()
        {
            let s = s.value;
            if s.crossed > self.status.crossed {
                self.crossed.push(self.status.target_id);
            }
            if s.complete && self.complete_at.is_none() {
                self.complete_at = Some(t);
            }
            self.status = s;
        }
        if ch == self.ch.estimate {
            let (Some(e), Some((truth, truth_psi)), Some(sp)) = (
                slot.as_any().downcast_ref::<Slot<Pose>>(),
                self.truth,
                self.setpoint,
            ) else {
                return;
            };
            self.samples.push(Sample {
                t,
                truth,
                truth_psi,
                estimate: e.value.p_fixed,
                estimate_psi: e.value.psi,
                setpoint: sp.p_fixed,
                setpoint_psi: sp.psi,
                estimate_valid: e.value.valid,
            });
        }
    }
}

/// Standard deviations of one error signal: x, y, z in cm, yaw in degrees.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Sigmas {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw_deg: f64,
}

fn sigmas(samples: &[&Sample], f: impl Fn(&Sample) -> (Vector3<f64>, f64)) -> Sigmas {
    let errs: Vec<(Vector3<f64>, f64)> = samples.iter().map(|s| f(s)).collect();
    let axis = |i: usize| sample_std(&errs.iter().map(|(e, _)| e[i] * 100.0).collect::<Vec<_>>());
    Sigmas {
        x: axis(0),
        y: axis(1),
        z: axis(2),
        yaw_deg: sample_std(&errs.iter().map(|(_, y)| y.to_degrees()).collect::<Vec<_>>()),
    }
}

/// Whether the run ended where it should: the last truth sample within `tol` metres of
/// its set-point (a mission that "completes" while the drone drifts away has failed).
pub fn ended_on_target(samples: &[Sample], tol: f64) -> bool {
    samples.last().is_some_and(|s| {
        (s.truth - s.setpoint).norm() <= tol && s.truth.iter().all(|v| v.is_finite())
    })
}

/// The figures of a run over the samples in `[from, to]` seconds.
#[derive(Clone, Copy, Debug)]
pub struct Figures {
    pub truth: Sigmas,
    pub estimate: Sigmas,
    pub estimator_rms_cm: f64,
    pub samples: usize,
}

pub fn figures(samples: &[Sample], from: f64, to: f64) -> Figures {
    let win: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.t >= from && s.t <= to && s.estimate_valid)
        .collect();
    let truth = sigmas(&win, |s| {
        (s.truth - s.setpoint, wrap_pi(s.truth_psi - s.setpoint_psi))
    });
    let estimate = sigmas(&win, |s| {
        (
            s.estimate - s.setpoint,
            wrap_pi(s.estimate_psi - s.setpoint_psi),
        )
    });
    // no samples: no RMS (NaN, `null` in JSON), as the deviations of (4.22) below 2
    let rms = (win
        .iter()
        .map(|s| (s.estimate - s.truth).norm_squared())
        .sum::<f64>()
        / win.len() as f64)
        .sqrt();
    Figures {
        truth,
        estimate,
        estimator_rms_cm: rms * 100.0,
        samples: win.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrected_sample_std_matches_hand_computation() {
        // mean 5, squared deviations 9+1+1+9 = 20, / (4-1) -> sqrt(20/3)
        let s = sample_std(&[2.0, 4.0, 6.0, 8.0]);
        assert!((s - (20.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert!(sample_std(&[1.0]).is_nan());
        assert_eq!(sample_std(&[3.0, 3.0, 3.0]), 0.0);
    }

    #[test]
    fn figures_use_the_window_and_units() {
        let mk = |t: f64, dx: f64| Sample {
            t,
            truth: Vector3::new(dx, 0.0, 4.0),
            truth_psi: 0.01 * dx,
            estimate: Vector3::new(2.0 * dx, 0.0, 4.0),
            estimate_psi: 0.0,
            setpoint: Vector3::new(0.0, 0.0, 4.0),
            setpoint_psi: 0.0,
            estimate_valid: true,
        };
        let s: Vec<Sample> = (0..100)
            .map(|i| mk(i as f64, if i % 2 == 0 { 0.01 } else { -0.01 }))
            .collect();
        let f = figures(&s, 10.0, 89.0);
        assert_eq!(f.samples, 80);
        let expect = (0.0001f64 * 80.0 / 79.0).sqrt() * 100.0; // cm
        assert!((f.truth.x - expect).abs() < 1e-9, "{}", f.truth.x);
        assert!((f.estimate.x - 2.0 * expect).abs() < 1e-9);
        assert_eq!(f.truth.y, 0.0);
        assert!((f.estimator_rms_cm - 1.0).abs() < 1e-9);
        assert!((f.truth.yaw_deg - (1e-8f64 * 80.0 / 79.0).sqrt().to_degrees()).abs() < 1e-9);
        // an empty window has no figures (not -0.000 cm over 0 samples)
        let f = figures(&s, 200.0, 300.0);
        assert_eq!(f.samples, 0);
        assert!(f.estimator_rms_cm.is_nan() && f.truth.x.is_nan());
    }
}
