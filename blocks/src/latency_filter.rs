//! `latency_filter`: the second-order complementary filter that recovers the vision delay
//! (thesis 4.7, 4.23-4.30).
//!
//! # Equations
//!
//! The vision position Q_V^f (input `vision`, a Pose from a position estimator) goes through the
//! low-pass `L_p(s) = (a s + b) / (s² + a s + b)` (4.24); the acceleration through the
//! high-pass `H_p(s) = s² / (s² + a s + b)` (4.23) after a double integration, i.e. through
//! `H_p(s) / s² = 1 / (s² + a s + b)`; the sum is the delay-compensated estimate
//! `Q̂^f = L_p Q_V^f + (H_p / s²) (a^f − a_g)`. Since `H_p + L_p = 1`, a position that the
//! acceleration describes exactly comes out with unit gain and the vision delay is only
//! seen through L_p (low frequencies). `a = 2ζω_c`, `b = ω_c²` with ω_c = 2π·0.1 Hz and
//! ζ = 0.7 give the thesis's a = 0.8796, b = 0.3948.
//!
//! The acceleration (4.25) `a^f = q ⊗ a^b ⊗ q*`: the specific force `imu.accel` (body FRD)
//! rotated by the Madgwick attitude `q = q_ned_body` into NED, then into the fixed frame by
//! `frames::r_fixed_ned` (North = the initial heading towards the marker).
//!
//! Gravity a_g (4.26): the thesis writes `[0, 0, 1]`, 1 g along NED +z (down), for an
//! accelerometer that reports gravity. Our `ImuSample.accel` is the specific force (it reads
//! (0, 0, −9.81) m/s² for a level body at rest), so at rest `a^f = r_fixed_ned (0, 0, −g) =
//! (0, +g, 0)` m/s²: a_g is (0, +9.81, 0) in the fixed frame (y up), and `a^f − a_g` is the
//! kinematic acceleration. As in the thesis, a_g is not assumed but auto-calibrated: the
//! mean of a^f over the first `calib_samples` (1400) IMU samples (the drone must be at
//! rest meanwhile). This also absorbs accelerometer bias and attitude misalignment at rest.
//!
//! # Discretisation (4.27-4.30)
//!
//! Tustin, `s = (2/T)(z − 1)/(z + 1)`, T = 1/rate, computed in [`Tustin::new`] from a, b
//! and the block's rate (never copied). With K = 2/T and D = K² + aK + b:
//! denominator `[1, (2b − 2K²)/D, (K² − aK + b)/D]`, L_p numerator `[(aK + b)/D, 2b/D,
//! (b − aK)/D]`, H_p numerator `K²[1, −2, 1]/D`, H_p/s² numerator `[1, 2, 1]/D`. At 200 Hz
//! this reproduces the thesis table: its L_p row (a0, b0, c0) = (0.002197, 4.924e−6,
//! −0.002192) and its "H_p" row (a2, b2, c2) = (6.236e−6, 1.247e−5, 6.236e−6), which is in
//! fact H_p/s² (the double integrator included), not the H_p of (4.23). The printed
//! denominator (−1.996, 0.9956) is rounded: used as printed its poles are 1.0181 and
//! 0.9779, one outside the unit circle (unstable); the exact one (−1.9956018, 0.9956117)
//! has complex poles of modulus 0.99781. Each biquad runs in the direct form of
//! (4.29-4.30), per fixed-frame axis, in f64.
//!
//! # Ports
//!
//! In `imu` (ImuSample, specific force used), `attitude` (Attitude, q_ned_body), `vision`
//! (Pose from a position estimator: the delayed vision position Q_V^f; named `vision`, not
//! `pose`, because the registry wants port names unique across inputs and outputs). Out `pose` (Pose: the
//! compensated p_fixed; v_fixed, q_fixed_body, psi, valid passed from the input) and
//! `status` (LatencyFilterStatus: calibrating flag, samples, a_g, a^f − a_g, rejections).
//!
//! # Parameters
//!
//! `a` (1/s, default 0.8796), `b` (1/s², default 0.3948), `calib_samples` (default 1400).
//!
//! # Safe behaviour
//!
//! Until the calibration ends the output is the vision pose unfiltered
//! (`status.calibrating = true`). Non-finite accelerations, attitudes or vision positions
//! (and absurd ones: specific force above 1e4 m/s², position above 1e5 m, which also keeps
//! the calibration sum and the filter state finite) are rejected and counted; the filter then does not advance and holds its last output.
//! Without an IMU sample or attitude the filter does not advance either. While the input
//! pose is invalid the output is invalid and held; when it becomes valid again the filter
//! restarts from the vision position (as after calibration), so an old state does not
//! drag the estimate.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::r_fixed_ned;
use dart_framework::msg::{Attitude, Health, ImuSample, LatencyFilterStatus, Pose};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// Larger specific forces (about 1000 g) are sensor garbage, rejected like NaN; the bound
/// also keeps the calibration sum and the filter state finite.
const MAX_ACCEL: f64 = 1e4;
/// Larger vision positions (m) are garbage, rejected like NaN.
const MAX_POSITION: f64 = 1e5;

const IMU: In<ImuSample> =
    In::new(0, "imu", "IMU sample, body FRD (specific force accel)").required();
const ATTITUDE: In<Attitude> =
    In::new(1, "attitude", "Madgwick attitude q_ned_body for (4.25)").required();
const POSE_IN: In<Pose> = In::new(
    2,
    "vision",
    "vision-based Pose from a position estimator (delayed)",
)
.required();
const POSE: Out<Pose> = Out::new(0, "pose", "delay-compensated pose, fixed frame");
const STATUS: Out<LatencyFilterStatus> = Out::new(1, "status", "calibration and diagnostics");
const REJECTED: Counter = Counter::new(
    0,
    "rejected",
    "non-finite or implausible IMU, attitude or vision inputs (also `status.rejected`)",
);
const HEALTH: Out<Health> = Out::health(2, &[REJECTED.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "latency_filter",
    doc: "Second-order complementary latency filter (4.23-4.30): Q̂ = L_p(Q_V) + H_p/s²(a^f − a_g), \
          a^f = q ⊗ a^b ⊗ q* in the fixed frame, a_g auto-calibrated; Tustin at the block rate.",
    inputs: &[IMU.spec(), ATTITUDE.spec(), POSE_IN.spec()],
    outputs: &[POSE.spec(), STATUS.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "a",
            ParamKind::Float {
                min: 1e-3,
                max: 100.0,
            },
            "1/s",
        )
        .default("0.8796")
        .doc("a of (4.23-4.24): 2ζω_c (thesis: ζ = 0.7, ω_c = 2π·0.1 Hz)"),
        ParamSpec::new(
            "b",
            ParamKind::Float {
                min: 1e-4,
                max: 1000.0,
            },
            "1/s^2",
        )
        .default("0.3948")
        .doc("b of (4.23-4.24): ω_c²"),
        ParamSpec::new(
            "calib_samples",
            ParamKind::Int {
                min: 1,
                max: 1_000_000,
            },
            "1",
        )
        .default("1400")
        .doc("IMU samples averaged at start-up for a_g (drone at rest)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    build,
    portable: true,
};

/// Tustin coefficients of the filter at one sampling rate (4.27-4.28), normalised so that
/// `den[0] = 1`. Indices are powers z², z¹, z⁰ (the thesis's a, b, c).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tustin {
    /// a1, b1, c1 = a3, b3, c3: `s² + a s + b`.
    pub den: [f64; 3],
    /// a0, b0, c0: L_p (4.24).
    pub lp: [f64; 3],
    /// H_p of (4.23) itself (not run; for the complementarity check).
    pub hp: [f64; 3],
    /// a2, b2, c2: H_p / s² = 1 / (s² + a s + b), applied to the acceleration.
    pub hp_over_s2: [f64; 3],
}

impl Tustin {
    /// Tustin (bilinear, no pre-warping) of (4.23-4.24) at `rate_hz`.
    pub fn new(a: f64, b: f64, rate_hz: f64) -> Self {
        let k = 2.0 * rate_hz;
        let k2 = k * k;
        let d = k2 + a * k + b;
        Self {
            den: [1.0, (2.0 * b - 2.0 * k2) / d, (k2 - a * k + b) / d],
            lp: [(a * k + b) / d, 2.0 * b / d, (b - a * k) / d],
            hp: [k2 / d, -2.0 * k2 / d, k2 / d],
            hp_over_s2: [1.0 / d, 2.0 / d, 1.0 / d],
        }
    }

    /// The two poles of `z² + den[1] z + den[2]` as (re, im) pairs.
    pub fn poles(den: &[f64; 3]) -> [(f64, f64); 2] {
        let (p, q) = (den[1] / den[0], den[2] / den[0]);
        let disc = p * p / 4.0 - q;
        if disc >= 0.0 {
            let r = disc.sqrt();
            [(-p / 2.0 + r, 0.0), (-p / 2.0 - r, 0.0)]
        } else {
            let i = (-disc).sqrt();
            [(-p / 2.0, i), (-p / 2.0, -i)]
        }
    }
}

/// A second-order section in the direct form of (4.29-4.30), one per fixed-frame axis:
/// `y_t = −b y_{t−1} − c y_{t−2} + a' x_t + b' x_{t−1} + c' x_{t−2}`.
#[derive(Clone, Copy, Debug)]
struct Biquad {
    num: [f64; 3],
    den: [f64; 3],
    x: [Vector3<f64>; 2],
    y: [Vector3<f64>; 2],
}

impl Biquad {
    fn new(num: [f64; 3], den: [f64; 3]) -> Self {
        Self {
            num,
            den,
            x: [Vector3::zeros(); 2],
            y: [Vector3::zeros(); 2],
        }
    }

    /// Sets the past to a constant input `x` with its steady output `y`.
    fn reset(&mut self, x: Vector3<f64>, y: Vector3<f64>) {
        self.x = [x; 2];
        self.y = [y; 2];
    }

    fn step(&mut self, x: &Vector3<f64>) -> Vector3<f64> {
        let [a, b, c] = self.num;
        let y = -self.y[0] * self.den[1] - self.y[1] * self.den[2]
            + x * a
            + self.x[0] * b
            + self.x[1] * c;
        self.x = [*x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// The latency filter block.
pub struct LatencyFilter {
    coeffs: Tustin,
    lp: Biquad,
    acc: Biquad,
    calib_target: u32,
    calib_sum: Vector3<f64>,
    status: LatencyFilterStatus,
    /// The filter state matches the vision (false after calibration or invalid input).
    running: bool,
    out: Pose,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let n = p.i64("calib_samples")?;
    let n = u32::try_from(n).map_err(|_| ParamError::new("calib_samples", "too large"))?;
    Ok(Box::new(LatencyFilter::new(
        p.f64("a")?,
        p.f64("b")?,
        f64::from(ctx.rate_hz),
        n,
    )))
}

impl LatencyFilter {
    pub fn new(a: f64, b: f64, rate_hz: f64, calib_samples: u32) -> Self {
        let coeffs = Tustin::new(a, b, rate_hz);
        Self {
            lp: Biquad::new(coeffs.lp, coeffs.den),
            acc: Biquad::new(coeffs.hp_over_s2, coeffs.den),
            coeffs,
            calib_target: calib_samples.max(1),
            calib_sum: Vector3::zeros(),
            status: LatencyFilterStatus {
                calibrating: true,
                ..Default::default()
            },
            running: false,
            out: Pose::default(),
        }
    }

    /// The discrete coefficients in use.
    pub fn coefficients(&self) -> &Tustin {
        &self.coeffs
    }

    fn reject(&mut self) {
        self.status.rejected = self.status.rejected.saturating_add(1);
    }

    /// a^f (4.25) in the fixed frame from a good IMU sample and attitude.
    fn accel_fixed(&mut self, io: &Io<'_>) -> Option<Vector3<f64>> {
        let imu = io.fresh(IMU)?;
        let q = io.read(ATTITUDE)?.q;
        let ok_q = q.coords.iter().all(|v| v.is_finite()) && (q.coords.norm() - 1.0).abs() < 1e-3;
        let ok_a = imu.accel.norm() <= MAX_ACCEL; // false for NaN too
        if !ok_q || !ok_a {
            self.reject();
            return None;
        }
        let q = UnitQuaternion::new_normalize(q.into_inner());
        let r: Rotation3<f64> = r_fixed_ned();
        Some(r * (q * imu.accel))
    }
}

impl Block for LatencyFilter {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let a_f = self.accel_fixed(io);
        let vision = io.read(POSE_IN).copied();
        let vision = match vision {
            Some(v) if v.p_fixed.norm() <= MAX_POSITION => Some(v),
            Some(_) => {
                self.reject();
                None
            }
            None => None,
        };

        if self.status.calibrating {
            if let Some(a) = a_f {
                self.calib_sum += a;
                self.status.calib_samples += 1;
                if self.status.calib_samples >= self.calib_target {
                    self.status.a_g_fixed = self.calib_sum / f64::from(self.status.calib_samples);
                    self.status.calibrating = false;
                }
            }
            if let Some(v) = vision {
                self.out = v; // unfiltered while calibrating
            }
        } else if let Some(v) = vision {
            if !v.valid {
                self.running = false;
                self.out.valid = false;
            } else if !self.running {
                // (re)start from the vision position: L_p in steady state, no acceleration
                self.lp.reset(v.p_fixed, v.p_fixed);
                self.acc.reset(Vector3::zeros(), Vector3::zeros());
                self.running = true;
                self.out = v;
            } else if let Some(a) = a_f {
                let x3 = a - self.status.a_g_fixed;
                self.status.a_fixed = x3;
                let y0 = self.lp.step(&v.p_fixed);
                let y2 = self.acc.step(&x3);
                self.out = Pose {
                    p_fixed: y0 + y2,
                    ..v
                };
            }
            // no acceleration this release: the filter does not advance, output held
        }
        io.write(POSE, self.out);
        io.write(STATUS, self.status);
        io.count_to(REJECTED, u64::from(self.status.rejected));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::position_common::testkit::{Harness, q_ned};
    use dart_framework::msg::frames::q_fixed_body_from_ned;
    use nalgebra::Complex;

    const A: f64 = 0.8796;
    const B: f64 = 0.3948;

    fn rel(x: f64, y: f64) -> f64 {
        ((x - y) / y).abs()
    }

    #[test]
    fn tustin_reproduces_the_thesis_table_at_200_hz() {
        let t = Tustin::new(A, B, 200.0);
        // L_p row (a0, b0, c0), four printed digits
        assert!(rel(t.lp[0], 0.002197) < 5e-4, "{}", t.lp[0]);
        assert!(rel(t.lp[1], 4.924e-6) < 5e-4, "{}", t.lp[1]);
        assert!(rel(t.lp[2], -0.002192) < 5e-4, "{}", t.lp[2]);
        // the table's "H_p" row is H_p/s² = 1/(s² + as + b)
        assert!(rel(t.hp_over_s2[0], 6.236e-6) < 5e-4);
        assert!(rel(t.hp_over_s2[1], 1.247e-5) < 5e-4);
        assert!(rel(t.hp_over_s2[2], 6.236e-6) < 5e-4);
        // denominator: the table's rounding of the exact values
        assert!((t.den[1] - -1.996).abs() < 5e-4 && (t.den[2] - 0.9956).abs() < 5e-5);
        assert!((t.den[1] - -1.995_601_812_466_9).abs() < 1e-12);
        assert!((t.den[2] - 0.995_611_660_786_158).abs() < 1e-12);
        // the H_p of (4.23) itself does not match the table (it is 160000/D ≈ 0.998)
        assert!(t.hp[0] > 0.99);
    }

    #[test]
    fn complementary_and_unit_dc_gain() {
        for fs in [44.0, 200.0, 1000.0] {
            let t = Tustin::new(A, B, fs);
            for i in 0..3 {
                assert!((t.hp[i] + t.lp[i] - t.den[i]).abs() < 1e-15, "Hp + Lp = 1");
            }
            let sum = |c: &[f64; 3]| c[0] + c[1] + c[2];
            assert!((sum(&t.lp) / sum(&t.den) - 1.0).abs() < 1e-9, "L_p(1) = 1");
            assert!(sum(&t.hp).abs() < 1e-12, "H_p(1) = 0");
            // H_p/s² at DC is 1/b (z = 1 ⇔ s = 0)
            assert!((sum(&t.hp_over_s2) / sum(&t.den) * B - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn poles_exact_stable_table_rounding_unstable() {
        let t = Tustin::new(A, B, 200.0);
        eprintln!("200 Hz Tustin: {t:?}");
        for (re, im) in Tustin::poles(&t.den) {
            let m = (re * re + im * im).sqrt();
            assert!(m < 1.0 && (m - 0.995_611_660_786_158_f64.sqrt()).abs() < 1e-12);
            assert!(im.abs() > 0.0, "complex pair (ζ = 0.7)");
        }
        // z = e^{sT}: the continuous poles −ζω ± jω√(1−ζ²) map to these
        let p = Tustin::poles(&[1.0, -1.996, 0.9956]);
        assert!(
            (p[0].0 - 1.018_099_751).abs() < 1e-8 && p[0].1 == 0.0,
            "{p:?}"
        );
        assert!((p[1].0 - 0.977_900_248).abs() < 1e-8);
    }

    #[test]
    fn rounded_table_filter_diverges_exact_does_not() {
        let t = Tustin::new(A, B, 200.0);
        let mut exact = Biquad::new(t.lp, t.den);
        let mut table = Biquad::new([0.002197, 4.924e-6, -0.002192], [1.0, -1.996, 0.9956]);
        let one = Vector3::new(1.0, 0.0, 0.0);
        let (mut e, mut r) = (Vector3::zeros(), Vector3::zeros());
        for _ in 0..200 * 60 {
            e = exact.step(&one);
            r = table.step(&one);
        }
        assert!((e.x - 1.0).abs() < 1e-9, "{}", e.x);
        assert!(r.x.abs() > 1e6, "{}", r.x);
    }

    /// A run: calibration at rest then `f(t)` = (position, acceleration) of the truth in the
    /// fixed frame from t = 0 after calibration; vision delayed by `delay` s.
    struct Run {
        h: Harness,
        q: UnitQuaternion<f64>,
    }

    impl Run {
        fn new(q: UnitQuaternion<f64>) -> Self {
            Self {
                h: Harness::new(&SPEC, &[], 200),
                q,
            }
        }
        fn step(
            &mut self,
            p_vision: Vector3<f64>,
            a_true: Vector3<f64>,
        ) -> (Pose, LatencyFilterStatus) {
            let r_fb = q_fixed_body_from_ned(&self.q);
            let f_fixed = a_true + Vector3::new(0.0, 9.81, 0.0);
            let accel = r_fb.inverse() * f_fixed;
            self.h.put(
                0,
                ImuSample {
                    gyro: Vector3::zeros(),
                    accel,
                },
            );
            self.h.put(1, Attitude { q: self.q });
            self.h.put(
                2,
                Pose {
                    p_fixed: p_vision,
                    valid: true,
                    ..Default::default()
                },
            );
            let p = self.h.step::<Pose>(0);
            (p, self.h.output::<LatencyFilterStatus>(1))
        }
    }

    #[test]
    fn calibrates_then_holds_a_constant_vision_position() {
        let mut r = Run::new(q_ned(0.1, -0.05, 0.3));
        let p0 = Vector3::new(0.3, 1.0, 4.0);
        for i in 0..1400 {
            let (p, s) = r.step(
                p0 + Vector3::new(0.0, 0.001 * f64::from(i), 0.0),
                Vector3::zeros(),
            );
            assert_eq!(s.calibrating, i < 1399, "{i}");
            if i < 1399 {
                // unfiltered vision
                assert_eq!(p.p_fixed, p0 + Vector3::new(0.0, 0.001 * f64::from(i), 0.0));
            }
        }
        let (_, s) = r.step(p0, Vector3::zeros());
        // a^f = q ⊗ a^b ⊗ q* of the specific force at rest: +g up in the fixed frame
        assert!(
            (s.a_g_fixed - Vector3::new(0.0, 9.81, 0.0)).norm() < 1e-12,
            "{:?}",
            s.a_g_fixed
        );
        assert_eq!(s.calib_samples, 1400);
        // step the vision by 0.5 m along x: the output follows the L_p step response
        // 1 − e^{−σt}(cos ω_d t − σ/ω_d sin ω_d t), σ = a/2, ω_d = √(b − σ²)
        let (sig, wd) = (A / 2.0, (B - A * A / 4.0).sqrt());
        let p1 = p0 + Vector3::new(0.5, 0.0, 0.0);
        let mut last = Pose::default();
        for k in 0..200 * 60 {
            let (p, _) = r.step(p1, Vector3::zeros());
            let t = f64::from(k) / 200.0;
            let want = 0.5
                * (1.0 - libm::exp(-sig * t) * (libm::cos(wd * t) - sig / wd * libm::sin(wd * t)));
            assert!(
                (p.p_fixed.x - p0.x - want).abs() < 2e-3,
                "t {t}: {} vs {want}",
                p.p_fixed.x - p0.x
            );
            assert!((p.p_fixed.y - p0.y).abs() < 1e-9 && (p.p_fixed.z - p0.z).abs() < 1e-9);
            last = p;
        }
        assert!(
            (last.p_fixed - p1).norm() < 1e-6,
            "converges to the vision position"
        );
    }

    /// Fits c0 + c1 sin ωt + c2 cos ωt over whole periods: (amplitude, phase).
    fn fit(samples: &[(f64, f64)], w: f64) -> Complex<f64> {
        let n = samples.len() as f64;
        let (mut s, mut c) = (0.0, 0.0);
        for (t, y) in samples {
            s += y * libm::sin(w * t);
            c += y * libm::cos(w * t);
        }
        // y = Im(G e^{jωt}) = |G| sin(ωt + arg G)  ⇒  s = Re(G) n/2, c = Im(G) n/2
        Complex::new(2.0 * s / n, 2.0 * c / n)
    }

    #[test]
    fn leads_a_delayed_vision_signal() {
        // truth: y(t) = sin ωt (m) along altitude, 0.5 Hz; vision delayed by 0.2 s = 40
        // samples; true acceleration −ω² sin ωt. Tilted attitude to exercise (4.25).
        let f = 0.5;
        let w = std::f64::consts::TAU * f;
        let delay = 40; // samples of 5 ms
        let mut r = Run::new(q_ned(-0.2, 0.15, -0.4));
        let base = Vector3::new(0.0, 1.0, 4.0);
        for _ in 0..1400 {
            r.step(base, Vector3::zeros());
        }
        let truth = |k: i64| -> f64 {
            if k < 0 {
                0.0
            } else {
                libm::sin(w * k as f64 / 200.0)
            }
        };
        let mut out = Vec::new();
        let mut vis = Vec::new();
        for k in 0..200 * 70_i64 {
            let t = k as f64 / 200.0;
            let pv = base + Vector3::new(0.0, truth(k - delay), 0.0);
            let acc = if k < 0 {
                0.0
            } else {
                -w * w * libm::sin(w * t)
            };
            let (p, _) = r.step(pv, Vector3::new(0.0, acc, 0.0));
            if k >= 200 * 60 {
                out.push((t, p.p_fixed.y - base.y));
                vis.push((t, pv.y - base.y));
            }
        }
        let g_out = fit(&out, w);
        let g_vis = fit(&vis, w);
        let lag = |g: Complex<f64>| -g.arg() / w;
        assert!((lag(g_vis) - 0.2).abs() < 1e-9, "{}", lag(g_vis));
        // closed form of the discrete filter: L_p(z) z^{−40} + (H_p/s²)(z)·(−ω²), z = e^{jωT}
        let t = Tustin::new(A, B, 200.0);
        let z = Complex::new(0.0, w / 200.0).exp();
        let ev = |c: &[f64; 3]| z * z * c[0] + z * c[1] + c[2];
        let want = ev(&t.lp) / ev(&t.den) * z.powi(-delay as i32)
            - ev(&t.hp_over_s2) / ev(&t.den) * (w * w);
        eprintln!(
            "0.5 Hz: vision lag {:.4} s, filter |G| {:.4} lag {:.4} s, closed form {want}",
            lag(g_vis),
            g_out.norm(),
            lag(g_out)
        );
        assert!((g_out - want).norm() < 1e-6, "{g_out} vs {want}");
        // the continuous filter gives |G| = 0.8283, lag −0.0115 s: the lag goes from 0.2 s
        // to about 0.01 s (slightly leading), at the price of amplitude distortion
        assert!((g_out.norm() - 0.8283).abs() < 1e-3, "{}", g_out.norm());
        assert!(lag(g_out).abs() < 0.02, "{}", lag(g_out));
        assert!(lag(g_vis) - lag(g_out).abs() > 0.18);
    }

    #[test]
    fn rejects_garbage_and_restarts_after_invalid_vision() {
        let mut r = Run::new(UnitQuaternion::identity());
        let p0 = Vector3::new(0.0, 1.0, 4.0);
        for _ in 0..1400 {
            r.step(p0, Vector3::zeros());
        }
        let (good, _) = r.step(p0, Vector3::zeros());
        // NaN acceleration: held output, counted
        r.h.put(
            0,
            ImuSample {
                gyro: Vector3::zeros(),
                accel: Vector3::new(f64::NAN, 0.0, 0.0),
            },
        );
        r.h.put(
            2,
            Pose {
                p_fixed: p0,
                valid: true,
                ..Default::default()
            },
        );
        let p = r.h.step::<Pose>(0);
        let s = r.h.output::<LatencyFilterStatus>(1);
        assert_eq!(p, good);
        assert_eq!(s.rejected, 1);
        // NaN vision: rejected too
        r.h.put(
            0,
            ImuSample {
                gyro: Vector3::zeros(),
                accel: Vector3::new(0.0, 0.0, -9.81),
            },
        );
        r.h.put(
            2,
            Pose {
                p_fixed: Vector3::new(f64::NAN, 0.0, 0.0),
                valid: true,
                ..Default::default()
            },
        );
        let p = r.h.step::<Pose>(0);
        assert!(p.p_fixed.iter().all(|v| v.is_finite()));
        assert_eq!(r.h.output::<LatencyFilterStatus>(1).rejected, 2);
        // invalid vision, then valid far away: restarts there at once
        r.h.put(
            0,
            ImuSample {
                gyro: Vector3::zeros(),
                accel: Vector3::new(0.0, 0.0, -9.81),
            },
        );
        r.h.put(
            2,
            Pose {
                p_fixed: p0,
                valid: false,
                ..Default::default()
            },
        );
        assert!(!r.h.step::<Pose>(0).valid);
        let far = Vector3::new(2.0, 1.5, 3.0);
        let (p, _) = r.step(far, Vector3::zeros());
        assert!(p.valid && p.p_fixed == far);
        let (p, _) = r.step(far, Vector3::zeros());
        assert!((p.p_fixed - far).norm() < 1e-12);
    }
}
