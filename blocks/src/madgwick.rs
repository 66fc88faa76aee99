//! `madgwick`: the Madgwick IMU attitude filter of 4.5.2 (gyroscope + accelerometer, no
//! magnetometer), in the NED frame, quaternion out. Default rate 200 Hz (the thesis's
//! fusion thread).
//!
//! # Frames and the cost function (4.11-4.17)
//!
//! The state is q̂ = q_ned_body (4.11, scalar first): it rotates body (FRD) vectors into
//! NED, `v_ned = q̂ v_body q̂*`. The gyro quaternion ω = [0, ω_x, ω_y, ω_z] (4.12) is the
//! body rate in FRD, and the gyro derivative is `q̇_ω = ½ q̂ ⊗ ω`.
//!
//! The thesis takes gravity along +z of NED, g_NED = [0, 0, 0, 1] (4.15), and the
//! accelerometer as measuring "a reaction force that counteracts gravity". The message's
//! `accel` is the *specific force* (level at rest: (0, 0, −9.81) FRD), which points *up*;
//! so the measured direction of gravity in the body is `s = −accel/‖accel‖`, and the cost
//! of (4.16) is Madgwick's
//!
//! ```text
//! f(q, s) = q* ⊗ g_NED ⊗ q − s
//!         = [2(q_x q_z − q_w q_y) − s_x,  2(q_w q_x + q_y q_z) − s_y,  2(½ − q_x² − q_y²) − s_z]
//! ∇f      = Jᵀ f,  J = [[−2q_y, 2q_z, −2q_w, 2q_x], [2q_x, 2q_w, 2q_z, 2q_y], [0, −4q_x, −4q_y, 0]]
//! ```
//!
//! (columns of J in the order w, x, y, z). A level body at rest has s = (0, 0, 1) and
//! f(identity) = 0: the identity attitude. Feeding `+accel` instead would make the filter
//! converge to the upside-down attitude; the test `level_at_rest_is_identity` pins the sign.
//!
//! # The two forms (param `form`)
//!
//! * `"beta"` (default), the common form (Madgwick 2010 report, IMU algorithm, and
//!   x-io's `MadgwickAHRSupdateIMU`): `q̂_k = normalise(q̂_{k−1} + (q̇_ω − β ∇f/‖∇f‖) T)`.
//! * `"fused"`, the thesis's form (4.13, 4.17, 4.18):
//!   `q_g = q̂_{k−1} + q̇_ω T` (4.13), `q_a = q̂_{k−1} − μ ∇f/‖∇f‖` (4.17),
//!   `q̂_k = normalise(γ q_a + (1 − γ) q_g)` (4.18). μ is constant, as in the thesis.
//!
//! **How they relate (exact).** Expanding (4.18):
//! `γ q_a + (1−γ) q_g = q̂ + T[(1−γ) q̇_ω − (γμ/T) ∇f/‖∇f‖]`. Since `q̇_ω` is linear in ω,
//! the fused form with (γ, μ) on gyro reading ω is *identically* the β form with
//! `β = γ μ / T` on the reading `(1−γ) ω` (test `fused_form_is_beta_form_with_scaled_gyro`,
//! equal to 1e-12 over a 60 s run). Equivalently it is the β form with `β = γμ/((1−γ)T)`
//! and a time step `(1−γ)T`. So the two coincide only in the limit γ → 0 with γμ/T held
//! fixed; for γ > 0 the fused form under-integrates the gyro by the factor (1 − γ), a
//! scale-factor error of γ (harmless on tilt, which the accelerometer corrects; it shows
//! as a γ-relative error in yaw rotation). This is the limit Madgwick's report takes: with
//! μ = α‖q̇_ω‖T, α > 1 ("large") and γ balancing the two rates, `(1−γ)β = γμ/T`, i.e.
//! `γ = β/(μ/T + β)`, γ ≪ 1 and q̂ ≈ q̂ + (q̇_ω − β∇f/‖∇f‖)T. With a constant μ the
//! equivalent β is γμ/T, which depends on the rate: retune γ when the rate changes.
//! The defaults γ = 0.0017, μ = 0.1 at 200 Hz give β = 0.034 s⁻¹ and a 0.17 % gyro scale
//! error.
//!
//! **Choice of β.** β = 0.033 s⁻¹ (the value used for the IMU case in Madgwick's report,
//! `β = √(3/4) ω̃_β` with a gyro error ω̃_β ≈ 0.038 rad/s ≈ 2.2 °/s). The correction turns
//! the estimate at up to 2β ≈ 0.066 rad/s: well above the 0.01 rad/s gyro bias of a
//! MEMS IMU like the thesis's, so tilt does not drift, and slow enough that 1-2 m/s²
//! of manoeuvring acceleration moves the tilt estimate little (measured in the tests).
//!
//! # Initialisation
//!
//! The first sample with a valid accelerometer reading *sets* q̂ from it (roll
//! φ = atan2(−f_y, −f_z), pitch θ = atan2(f_x, √(f_y² + f_z²)), yaw 0, i.e. North = the
//! initial heading), with no gyro step: no convergence transient. Until then nothing is
//! written (downstream sees no attitude rather than a made-up one).
//!
//! # Ports, parameters, safe behaviour
//!
//! * in `imu`: `ImuSample` (`imu.gyro.x|y|z` rad/s FRD, `imu.accel.x|y|z` m/s² specific
//!   force FRD); only fresh samples are used, each as one step of T = `ctx.period_s()`.
//! * out `attitude`: `Attitude` (`attitude.q.w|x|y|z`), q_ned_body.
//! * `form` "beta" | "fused"; `beta` s⁻¹ [0, 10] default 0.033; `gamma` [0, 1] default
//!   0.0017; `mu` [0, 10] default 0.1 (quaternion step, dimensionless).
//! * Non-finite or zero-norm accelerometer (or a zero gradient): the correction is
//!   skipped, the step is gyro only (fused form: q̂ = normalise(q_g)); unusable readings
//!   are counted on the `health` output (`bad_accel`) (an exactly zero gradient is not: nothing to correct). Non-finite gyro: the estimate is held (no step), counted as `bad_gyro`.
//!   No fresh sample: the estimate is held. The output is always a unit quaternion.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{Attitude, Health, ImuSample};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};

const IMU: In<ImuSample> = In::new(
    0,
    "imu",
    "IMU sample, body FRD (gyro rad/s, specific force m/s²)",
)
.required();
const ATTITUDE: Out<Attitude> = Out::new(0, "attitude", "q_ned_body");
const BAD_GYRO: Counter = Counter::new(0, "bad_gyro", "non-finite gyro readings (estimate held)");
const BAD_ACCEL: Counter = Counter::new(
    1,
    "bad_accel",
    "unusable accelerometer readings (gyro integration only)",
);
const HEALTH: Out<Health> = Out::health(1, &[BAD_GYRO.spec(), BAD_ACCEL.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "madgwick",
    doc: "Madgwick IMU attitude filter (4.11-4.18), NED: gyro integration corrected by a \
          normalised gradient step towards gravity; form \"beta\" (common gain β) or \"fused\" \
          (the thesis's γ/μ fusion of (4.18)). Quaternion q_ned_body out.",
    inputs: &[IMU.spec()],
    outputs: &[ATTITUDE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "form",
            ParamKind::Str {
                choices: &["beta", "fused"],
            },
            "1",
        )
        .default("\"beta\"")
        .doc("\"beta\": q̇ = ½q⊗ω − β∇f/‖∇f‖; \"fused\": (4.13, 4.17, 4.18)"),
        ParamSpec::new(
            "beta",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "1/s",
        )
        .default("0.033")
        .doc("gain of the beta form"),
        ParamSpec::new("gamma", ParamKind::Float { min: 0.0, max: 1.0 }, "1")
            .default("0.0017")
            .doc("fused form: weight of the accelerometer quaternion (4.18)"),
        ParamSpec::new(
            "mu",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "1",
        )
        .default("0.1")
        .doc("fused form: gradient step size μ of (4.17)"),
    ],
    rates: RateSpec::Range { min: 1, max: 2000 },
    default_rate: 200,
    build,
    portable: true,
};

/// Which update the filter applies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Form {
    /// q̂ ← normalise(q̂ + (½ q̂⊗ω − β ∇f/‖∇f‖) T).
    Beta { beta: f64 },
    /// q̂ ← normalise(γ (q̂ − μ ∇f/‖∇f‖) + (1−γ)(q̂ + ½ q̂⊗ω T)) (4.13, 4.17, 4.18).
    Fused { gamma: f64, mu: f64 },
}

/// The Madgwick filter state.
#[derive(Clone, Debug)]
pub struct Madgwick {
    form: Form,
    /// q̂ = q_ned_body, kept of unit norm.
    q: Quaternion<f64>,
    initialised: bool,
}

/// What one filter step could not use (the block counts it on its `health` output).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// Nothing: the sample was used.
    Nothing,
    /// Non-finite gyro reading: the estimate is held.
    Gyro,
    /// Unusable accelerometer reading (non-finite or zero): gyro integration only (or,
    /// before initialisation, no initialisation).
    Accel,
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let form = match p.string("form")?.as_str() {
        "beta" => Form::Beta {
            beta: p.f64("beta")?,
        },
        "fused" => Form::Fused {
            gamma: p.f64("gamma")?,
            mu: p.f64("mu")?,
        },
        other => return Err(ParamError::new("form", format!("unknown form \"{other}\""))),
    };
    Ok(Box::new(Madgwick::new(form)))
}

/// ½ q ⊗ [0, ω]: the quaternion derivative of the gyro (4.13).
pub fn q_dot_gyro(q: &Quaternion<f64>, omega: &Vector3<f64>) -> Quaternion<f64> {
    (q * Quaternion::from_imag(*omega)) * 0.5
}

/// ∇f = Jᵀ f of the gravity cost (4.16) for the measured gravity direction `s` (unit,
/// body frame), as a quaternion (w, x, y, z).
pub fn gradient(q: &Quaternion<f64>, s: &Vector3<f64>) -> Quaternion<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let f1 = 2.0 * (x * z - w * y) - s.x;
    let f2 = 2.0 * (w * x + y * z) - s.y;
    let f3 = 2.0 * (0.5 - x * x - y * y) - s.z;
    Quaternion::new(
        -2.0 * y * f1 + 2.0 * x * f2,
        2.0 * z * f1 + 2.0 * w * f2 - 4.0 * x * f3,
        -2.0 * w * f1 + 2.0 * z * f2 - 4.0 * y * f3,
        2.0 * x * f1 + 2.0 * y * f2,
    )
}

/// Roll and pitch from a specific force reading (yaw 0): q_ned_body of a body at rest.
/// `None` when the reading is non-finite or zero.
pub fn attitude_from_accel(accel: &Vector3<f64>) -> Option<UnitQuaternion<f64>> {
    let n = accel.norm();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    let roll = libm::atan2(-accel.y, -accel.z);
    let pitch = libm::atan2(accel.x, (accel.y * accel.y + accel.z * accel.z).sqrt());
    Some(UnitQuaternion::from_euler_angles(roll, pitch, 0.0))
}

/// The normalised gradient step direction ∇f/‖∇f‖ for a specific-force reading:
/// `Err(())` when the accelerometer reading is unusable, `Ok(None)` when the gradient
/// vanishes (the estimate already agrees exactly with the accelerometer).
fn correction(q: &Quaternion<f64>, accel: &Vector3<f64>) -> Result<Option<Quaternion<f64>>, ()> {
    let n = accel.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(());
    }
    let s = -accel / n; // measured direction of gravity (+z of NED), body frame
    let g = gradient(q, &s);
    let gn = g.norm();
    Ok((gn.is_finite() && gn > 0.0).then(|| g / gn))
}

impl Madgwick {
    pub fn new(form: Form) -> Self {
        Self {
            form,
            q: Quaternion::identity(),
            initialised: false,
        }
    }

    /// The current estimate q_ned_body, `None` before initialisation.
    pub fn attitude(&self) -> Option<UnitQuaternion<f64>> {
        self.initialised
            .then(|| UnitQuaternion::new_unchecked(self.q))
    }

    /// One filter step of length `dt` s with body rate `gyro` (rad/s, FRD) and specific
    /// force `accel` (m/s², FRD). The first usable sample initialises from the accelerometer.
    /// Returns what it could not use.
    pub fn update(&mut self, gyro: &Vector3<f64>, accel: &Vector3<f64>, dt: f64) -> Rejected {
        if !(gyro.x.is_finite() && gyro.y.is_finite() && gyro.z.is_finite()) {
            return Rejected::Gyro;
        }
        if !self.initialised {
            return match attitude_from_accel(accel) {
                Some(q) => {
                    self.q = q.into_inner();
                    self.initialised = true;
                    Rejected::Nothing
                }
                None => Rejected::Accel,
            };
        }
        let q = self.q;
        let q_dot = q_dot_gyro(&q, gyro);
        let (step, rejected) = match correction(&q, accel) {
            Ok(s) => (s, Rejected::Nothing),
            Err(()) => (None, Rejected::Accel),
        };
        let next = match (self.form, step) {
            (Form::Beta { beta }, Some(s)) => q + (q_dot - s * beta) * dt,
            (Form::Fused { gamma, mu }, Some(s)) => {
                let q_g = q + q_dot * dt; // (4.13)
                let q_a = q - s * mu; // (4.17)
                q_a * gamma + q_g * (1.0 - gamma) // (4.18)
            }
            (_, None) => q + q_dot * dt,
        };
        let n = next.norm();
        if n.is_finite() && n > 0.0 {
            self.q = next / n;
        }
        rejected
    }
}

impl Block for Madgwick {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        if let Some(imu) = io.fresh(IMU) {
            let (gyro, accel) = (imu.gyro, imu.accel);
            match self.update(&gyro, &accel, ctx.period_s()) {
                Rejected::Nothing => {}
                Rejected::Gyro => io.count(BAD_GYRO),
                Rejected::Accel => io.count(BAD_ACCEL),
            }
        }
        if let Some(q) = self.attitude() {
            io.write(ATTITUDE, Attitude { q });
        }
    }
}

/// The 4-vector (w, x, y, z) of a quaternion (tests, tools).
pub fn wxyz(q: &Quaternion<f64>) -> Vector4<f64> {
    Vector4::new(q.w, q.i, q.j, q.k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::math::gauss;
    use dart_framework::msg::{AnySlot, Slot};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::TAU;

    const RATE: f64 = 200.0;
    const DT: f64 = 1.0 / RATE;
    const G: f64 = 9.81;

    /// Independent reference: x-io's `MadgwickAHRSupdateIMU` (MadgwickAHRS.c, 2011),
    /// transcribed statement by statement in f64 (`invSqrt` → `1/sqrt`), with the
    /// accelerometer sign convention of that code (reads +1 g up at rest): we pass it
    /// −accel. One guard added: the C code divides by a zero gradient norm (NaN) when the
    /// estimate is exactly right; that never happens with noisy data, we assert it.
    struct Reference {
        q0: f64,
        q1: f64,
        q2: f64,
        q3: f64,
        beta: f64,
        sample_freq: f64,
    }

    impl Reference {
        #[allow(clippy::too_many_arguments)]
        fn update_imu(&mut self, gx: f64, gy: f64, gz: f64, mut ax: f64, mut ay: f64, mut az: f64) {
            let (q0, q1, q2, q3) = (self.q0, self.q1, self.q2, self.q3);
            // Rate of change of quaternion from gyroscope
            let mut q_dot1 = 0.5 * (-q1 * gx - q2 * gy - q3 * gz);
            let mut q_dot2 = 0.5 * (q0 * gx + q2 * gz - q3 * gy);
            let mut q_dot3 = 0.5 * (q0 * gy - q1 * gz + q3 * gx);
            let mut q_dot4 = 0.5 * (q0 * gz + q1 * gy - q2 * gx);
            if !((ax == 0.0) && (ay == 0.0) && (az == 0.0)) {
                let mut recip_norm = 1.0 / (ax * ax + ay * ay + az * az).sqrt();
                ax *= recip_norm;
                ay *= recip_norm;
                az *= recip_norm;
                let _2q0 = 2.0 * q0;
                let _2q1 = 2.0 * q1;
                let _2q2 = 2.0 * q2;
                let _2q3 = 2.0 * q3;
                let _4q0 = 4.0 * q0;
                let _4q1 = 4.0 * q1;
                let _4q2 = 4.0 * q2;
                let _8q1 = 8.0 * q1;
                let _8q2 = 8.0 * q2;
                let q0q0 = q0 * q0;
                let q1q1 = q1 * q1;
                let q2q2 = q2 * q2;
                let q3q3 = q3 * q3;
                // Gradient decent algorithm corrective step
                let mut s0 = _4q0 * q2q2 + _2q2 * ax + _4q0 * q1q1 - _2q1 * ay;
                let mut s1 = _4q1 * q3q3 - _2q3 * ax + 4.0 * q0q0 * q1 - _2q0 * ay - _4q1
                    + _8q1 * q1q1
                    + _8q1 * q2q2
                    + _4q1 * az;
                let mut s2 = 4.0 * q0q0 * q2 + _2q0 * ax + _4q2 * q3q3 - _2q3 * ay - _4q2
                    + _8q2 * q1q1
                    + _8q2 * q2q2
                    + _4q2 * az;
                let mut s3 = 4.0 * q1q1 * q3 - _2q1 * ax + 4.0 * q2q2 * q3 - _2q2 * ay;
                let ss = s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3;
                assert!(ss > 0.0, "reference: zero gradient");
                recip_norm = 1.0 / ss.sqrt();
                s0 *= recip_norm;
                s1 *= recip_norm;
                s2 *= recip_norm;
                s3 *= recip_norm;
                q_dot1 -= self.beta * s0;
                q_dot2 -= self.beta * s1;
                q_dot3 -= self.beta * s2;
                q_dot4 -= self.beta * s3;
            }
            let (mut q0, mut q1, mut q2, mut q3) = (q0, q1, q2, q3);
            q0 += q_dot1 * (1.0 / self.sample_freq);
            q1 += q_dot2 * (1.0 / self.sample_freq);
            q2 += q_dot3 * (1.0 / self.sample_freq);
            q3 += q_dot4 * (1.0 / self.sample_freq);
            let recip_norm = 1.0 / (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3).sqrt();
            self.q0 = q0 * recip_norm;
            self.q1 = q1 * recip_norm;
            self.q2 = q2 * recip_norm;
            self.q3 = q3 * recip_norm;
        }

        fn q(&self) -> UnitQuaternion<f64> {
            UnitQuaternion::new_normalize(Quaternion::new(self.q0, self.q1, self.q2, self.q3))
        }
    }

    /// Synthetic flight: truth attitude, gyro and accelerometer samples at 200 Hz.
    struct Data {
        truth: Vec<UnitQuaternion<f64>>,
        gyro: Vec<Vector3<f64>>,
        accel: Vec<Vector3<f64>>,
    }

    fn euler_truth(t: f64) -> (f64, f64, f64) {
        let roll = 0.38 * libm::sin(TAU * 0.25 * t) + 0.12 * libm::sin(TAU * 0.9 * t + 1.0);
        let pitch = 0.35 * libm::sin(TAU * 0.17 * t + 0.5) + 0.1 * libm::sin(TAU * 1.3 * t);
        let yaw = 1.2 * libm::sin(TAU * 0.05 * t) + 0.3 * libm::sin(TAU * 0.4 * t + 2.0);
        (roll, pitch, yaw)
    }

    /// `seconds` of motion; `disturbance` m/s² amplitude of linear-acceleration sinusoids
    /// (NED); gyro bias 0.01 rad/s per axis (signs vary), white noise of the brief.
    fn generate(seconds: f64, disturbance: f64, seed: u64) -> Data {
        let n = (seconds * RATE) as usize;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gyro_noise = 3.39e-4 * RATE.sqrt();
        let accel_noise = 4e-3 * RATE.sqrt();
        let bias = Vector3::new(0.01, -0.01, 0.01);
        let q_at = |k: usize| {
            let (r, p, y) = euler_truth(k as f64 * DT);
            UnitQuaternion::from_euler_angles(r, p, y)
        };
        let mut d = Data {
            truth: Vec::with_capacity(n),
            gyro: Vec::with_capacity(n),
            accel: Vec::with_capacity(n),
        };
        for k in 0..n {
            let t = k as f64 * DT;
            let q = q_at(k);
            // the gyro sample is the mean rate over the last interval (exact integral)
            let q_prev = q_at(k.saturating_sub(1));
            let w = if k == 0 {
                Vector3::zeros()
            } else {
                (q_prev.inverse() * q).scaled_axis() / DT
            };
            let noise = Vector3::from_fn(|_, _| gyro_noise * gauss(&mut rng));
            let a_lin = disturbance
                * Vector3::new(
                    libm::sin(TAU * 0.3 * t),
                    libm::sin(TAU * 0.7 * t + 1.0),
                    0.5 * libm::sin(TAU * 0.5 * t + 2.0),
                );
            let f_ned = a_lin - Vector3::new(0.0, 0.0, G);
            let f_body = q.inverse() * f_ned;
            let an = Vector3::from_fn(|_, _| accel_noise * gauss(&mut rng));
            d.truth.push(q);
            d.gyro.push(w + bias + noise);
            d.accel.push(f_body + an);
        }
        d
    }

    /// Angle between the estimated and true gravity directions in the body (rad).
    fn tilt_error(est: &UnitQuaternion<f64>, truth: &UnitQuaternion<f64>) -> f64 {
        let down = Vector3::z();
        let a = est.inverse() * down;
        let b = truth.inverse() * down;
        libm::atan2(a.cross(&b).norm(), a.dot(&b))
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// Runs the filter over the data; returns the estimates (first: initialisation).
    fn run(form: Form, d: &Data) -> Vec<UnitQuaternion<f64>> {
        let mut m = Madgwick::new(form);
        d.gyro
            .iter()
            .zip(&d.accel)
            .map(|(g, a)| {
                m.update(g, a, DT);
                m.attitude().unwrap()
            })
            .collect()
    }

    fn run_reference(
        beta: f64,
        d: &Data,
        q_init: &UnitQuaternion<f64>,
    ) -> Vec<UnitQuaternion<f64>> {
        let mut r = Reference {
            q0: q_init.w,
            q1: q_init.i,
            q2: q_init.j,
            q3: q_init.k,
            beta,
            sample_freq: RATE,
        };
        let mut out = vec![*q_init];
        for (g, a) in d.gyro.iter().zip(&d.accel).skip(1) {
            r.update_imu(g.x, g.y, g.z, -a.x, -a.y, -a.z);
            out.push(r.q());
        }
        out
    }

    fn tilt_rms(est: &[UnitQuaternion<f64>], d: &Data) -> f64 {
        let e: Vec<f64> = est
            .iter()
            .zip(&d.truth)
            .map(|(a, b)| tilt_error(a, b))
            .collect();
        rms(&e)
    }

    const BETA: Form = Form::Beta { beta: 0.033 };

    #[test]
    fn level_at_rest_is_identity() {
        let mut m = Madgwick::new(BETA);
        let acc = Vector3::new(0.0, 0.0, -G);
        for _ in 0..400 {
            m.update(&Vector3::zeros(), &acc, DT);
        }
        let q = m.attitude().unwrap();
        assert!(q.angle() < 1e-12, "{q:?}");
        // a tilted body at rest converges to its true tilt, not to the mirrored one
        let truth = UnitQuaternion::from_euler_angles(0.4, -0.25, 0.0);
        let f = truth.inverse() * Vector3::new(0.0, 0.0, -G);
        let mut m = Madgwick::new(BETA);
        m.update(&Vector3::zeros(), &Vector3::new(0.0, 0.0, -G), DT); // init level
        for _ in 0..(40.0 * RATE) as usize {
            m.update(&Vector3::zeros(), &f, DT);
        }
        let err = tilt_error(&m.attitude().unwrap(), &truth);
        assert!(err < 1e-3, "{err}");
    }

    #[test]
    fn initialises_from_the_accelerometer() {
        for (r, p) in [(0.3, -0.2), (-1.0, 0.6), (2.5, 0.1), (0.0, 0.0)] {
            let truth = UnitQuaternion::from_euler_angles(r, p, 0.0);
            let f = truth.inverse() * Vector3::new(0.0, 0.0, -G);
            let mut m = Madgwick::new(BETA);
            assert!(m.attitude().is_none());
            m.update(&Vector3::new(0.3, 0.2, 0.1), &f, DT);
            let q = m.attitude().unwrap();
            assert!(q.angle_to(&truth) < 1e-12, "{r} {p}: {q:?}");
        }
        // a zero or NaN first reading does not initialise
        let mut m = Madgwick::new(BETA);
        let r1 = m.update(&Vector3::zeros(), &Vector3::zeros(), DT);
        let r2 = m.update(&Vector3::zeros(), &Vector3::new(f64::NAN, 0.0, -G), DT);
        assert!(m.attitude().is_none());
        assert_eq!((r1, r2), (Rejected::Accel, Rejected::Accel));
    }

    #[test]
    fn gradient_is_jacobian_transpose_of_cost() {
        // numerical gradient of ½‖f‖² (∇ of ½fᵀf = Jᵀ f), quaternion treated as 4 free reals
        let q = Quaternion::new(0.8, 0.3, -0.4, 0.33);
        let s = Vector3::new(0.1, -0.3, 0.9).normalize();
        // f of the module doc, as a function of 4 free reals
        let f = |q: &Quaternion<f64>| {
            let (w, x, y, z) = (q.w, q.i, q.j, q.k);
            Vector3::new(
                2.0 * (x * z - w * y) - s.x,
                2.0 * (w * x + y * z) - s.y,
                2.0 * (0.5 - x * x - y * y) - s.z,
            )
        };
        let cost = |q: &Quaternion<f64>| 0.5 * f(q).norm_squared();
        // and f is q* ⊗ g_NED ⊗ q − s for a unit q: zero when s is the rotated +z
        let u = UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1);
        let fu = {
            let (w, x, y, z) = (u.w, u.i, u.j, u.k);
            let sv = u.inverse() * Vector3::z();
            Vector3::new(
                2.0 * (x * z - w * y) - sv.x,
                2.0 * (w * x + y * z) - sv.y,
                2.0 * (0.5 - x * x - y * y) - sv.z,
            )
        };
        assert!(fu.norm() < 1e-15, "{fu}");
        let g = gradient(&q, &s);
        let h = 1e-6;
        for i in 0..4 {
            let mut e = Vector4::zeros();
            e[i] = h;
            let d = |sign: f64| {
                let v = wxyz(&q) + e * sign;
                cost(&Quaternion::new(v[0], v[1], v[2], v[3]))
            };
            let num = (d(1.0) - d(-1.0)) / (2.0 * h);
            assert!(
                (num - wxyz(&g)[i]).abs() < 1e-8,
                "{i}: {num} vs {}",
                wxyz(&g)[i]
            );
        }
    }

    #[test]
    fn beta_form_equals_reference_and_is_accurate() {
        for (dist, bound_deg) in [(0.0, 0.35), (1.5, 3.5)] {
            let d = generate(60.0, dist, 7);
            let ours = run(BETA, &d);
            let reference = run_reference(0.033, &d, &ours[0]);
            let max_diff = ours
                .iter()
                .zip(&reference)
                .map(|(a, b)| (wxyz(a.as_ref()) - wxyz(b.as_ref())).abs().max())
                .fold(0.0f64, f64::max);
            assert!(max_diff < 1e-12, "disturbance {dist}: max diff {max_diff}");
            let e_ours = tilt_rms(&ours, &d);
            let e_ref = tilt_rms(&reference, &d);
            assert!(e_ours <= e_ref + 1e-12, "{e_ours} vs {e_ref}");
            let deg = e_ours.to_degrees();
            eprintln!("beta form, disturbance {dist} m/s²: tilt RMS {deg:.4} deg");
            assert!(deg < bound_deg, "disturbance {dist}: {deg} deg");
        }
    }

    #[test]
    fn fused_form_is_beta_form_with_scaled_gyro() {
        let d = generate(60.0, 1.0, 11);
        let (gamma, mu) = (0.0017, 0.1);
        let fused = run(Form::Fused { gamma, mu }, &d);
        let mut m = Madgwick::new(Form::Beta {
            beta: gamma * mu / DT,
        });
        let mut max_diff: f64 = 0.0;
        for (k, (g, a)) in d.gyro.iter().zip(&d.accel).enumerate() {
            m.update(&(g * (1.0 - gamma)), a, DT);
            let q = m.attitude().unwrap();
            max_diff = max_diff.max((wxyz(q.as_ref()) - wxyz(fused[k].as_ref())).abs().max());
        }
        assert!(max_diff < 1e-12, "{max_diff}");
    }

    #[test]
    fn fused_form_converges_and_tracks() {
        // from a 0.5 rad wrong start (first accel sample says level), at rest
        let truth = UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0);
        let f = truth.inverse() * Vector3::new(0.0, 0.0, -G);
        let form = Form::Fused {
            gamma: 0.0017,
            mu: 0.1,
        };
        let mut m = Madgwick::new(form);
        m.update(&Vector3::zeros(), &Vector3::new(0.0, 0.0, -G), DT);
        // 2β_eff = 0.068 rad/s: 0.5 rad in about 7.4 s
        let mut t_conv = None;
        for k in 0..(20.0 * RATE) as usize {
            m.update(&Vector3::zeros(), &f, DT);
            if t_conv.is_none() && tilt_error(&m.attitude().unwrap(), &truth) < 0.01 {
                t_conv = Some(k as f64 * DT);
            }
        }
        let t_conv = t_conv.expect("did not converge");
        assert!((6.0..9.0).contains(&t_conv), "{t_conv}");
        assert!(tilt_error(&m.attitude().unwrap(), &truth) < 1e-3);
        // tracks the synthetic flight
        for (dist, bound_deg) in [(0.0, 0.35), (1.5, 3.5)] {
            let d = generate(60.0, dist, 3);
            let deg = tilt_rms(&run(form, &d), &d).to_degrees();
            eprintln!("fused form, disturbance {dist} m/s²: tilt RMS {deg:.4} deg");
            assert!(deg < bound_deg, "{dist}: {deg}");
        }
    }

    #[test]
    fn gyro_only_without_correction_drifts_with_bias() {
        // β = 0: pure integration; the 0.01 rad/s bias must show as ~0.6 rad/min drift,
        // which the β form removes: the correction is doing the work.
        let d = generate(60.0, 0.0, 5);
        let e0 = tilt_rms(&run(Form::Beta { beta: 0.0 }, &d), &d);
        let e1 = tilt_rms(&run(BETA, &d), &d);
        assert!(e0 > 10.0 * e1, "{e0} {e1}");
    }

    #[test]
    fn garbage_is_counted_and_held() {
        let mut m = Madgwick::new(BETA);
        let acc = Vector3::new(0.0, 0.0, -G);
        m.update(&Vector3::zeros(), &acc, DT);
        let w = Vector3::new(0.0, 0.0, 1.0);
        m.update(&w, &acc, DT);
        let q1 = m.attitude().unwrap();
        assert_eq!(
            m.update(&Vector3::new(f64::NAN, 0.0, 0.0), &acc, DT),
            Rejected::Gyro
        );
        assert_eq!(
            m.update(&Vector3::new(0.0, f64::INFINITY, 0.0), &acc, DT),
            Rejected::Gyro
        );
        assert_eq!(m.attitude().unwrap(), q1);
        // bad accel: gyro only, exactly ½q⊗ω integration
        let q_expect = {
            let q = q1.into_inner();
            let n = q + q_dot_gyro(&q, &w) * DT;
            n / n.norm()
        };
        assert_eq!(
            m.update(&w, &Vector3::new(f64::NAN, 0.0, 0.0), DT),
            Rejected::Accel
        );
        assert_eq!(m.attitude().unwrap().into_inner(), q_expect);
        assert_eq!(m.update(&w, &Vector3::zeros(), DT), Rejected::Accel);
        // the block counts them on its health output (bad_gyro, bad_accel)
        let mut h = dart_framework::testing::BlockHarness::new(&SPEC, &[], 200).unwrap();
        for (g, a) in [
            (Vector3::zeros(), acc),
            (Vector3::new(f64::NAN, 0.0, 0.0), acc),
            (w, Vector3::zeros()),
            (w, Vector3::new(0.0, f64::NAN, 0.0)),
        ] {
            h.set_input(0, ImuSample { gyro: g, accel: a });
            h.step();
        }
        assert_eq!(h.health().counts[..2], [1, 2]);
        assert!((m.attitude().unwrap().norm() - 1.0).abs() < 1e-15);
    }

    struct Rig {
        input: Box<dyn AnySlot>,
        output: Vec<Box<dyn AnySlot>>,
        rng: ChaCha8Rng,
        stop: Option<String>,
        k: u64,
    }

    impl Rig {
        fn new() -> Self {
            Self {
                input: Slot::<ImuSample>::boxed(),
                output: SPEC.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                rng: ChaCha8Rng::seed_from_u64(0),
                stop: None,
                k: 0,
            }
        }
        /// One release at tick k (base = rate); `imu` published at this tick when Some.
        fn step(&mut self, b: &mut dyn Block, imu: Option<ImuSample>) -> Option<Attitude> {
            if let Some(s) = self.input.as_any_mut().downcast_mut::<Slot<ImuSample>>()
                && let Some(v) = imu
            {
                s.value = v;
                s.tick = Some(self.k);
            }
            let inputs = [Some(self.input.as_ref())];
            let prev = self.k.checked_sub(1);
            let mut io = Io::new(&SPEC, &inputs, &mut self.output, prev);
            let mut ctx = Context::new(self.k, self.k, 200, 200, &mut self.rng, &mut self.stop);
            b.step(&mut io, &mut ctx);
            assert_eq!(io.fault(), None);
            let written = io.written_mask() & 1 != 0;
            self.k += 1;
            let o = self.output[0].as_any().downcast_ref::<Slot<Attitude>>()?;
            written.then_some(o.value)
        }
    }

    #[test]
    fn block_uses_fresh_samples_and_spec_defaults() {
        let p = Params::resolve(SPEC.params, &[]).unwrap();
        let bc = BuildContext {
            name: "m".into(),
            rate_hz: 200,
            base_hz: 200,
        };
        let mut b = (SPEC.build)(&p, &bc).unwrap();
        let mut rig = Rig::new();
        assert_eq!(rig.step(b.as_mut(), None), None); // nothing yet
        let f =
            UnitQuaternion::from_euler_angles(0.2, 0.1, 0.0).inverse() * Vector3::new(0.0, 0.0, -G);
        let s = ImuSample {
            gyro: Vector3::new(0.0, 0.0, 0.5),
            accel: f,
        };
        let a0 = rig.step(b.as_mut(), Some(s)).unwrap();
        // same stale sample: held, not integrated again
        let a1 = rig.step(b.as_mut(), None).unwrap();
        assert_eq!(a0, a1);
        let a2 = rig.step(b.as_mut(), Some(s)).unwrap();
        // one step of the β form, by the free functions
        let mut m = Madgwick::new(BETA);
        m.update(&s.gyro, &s.accel, DT);
        m.update(&s.gyro, &s.accel, DT);
        assert_eq!(a2.q, m.attitude().unwrap());
        assert!(Params::resolve(SPEC.params, &[("form", "\"gain\"")]).is_err());
    }
}
