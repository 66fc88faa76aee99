//! `imu_sensor`: a MEMS IMU (gyroscope + accelerometer) sampled from the plant's
//! truth, with the discrete noise model of RotorS' `gazebo_imu_plugin` (also used by
//! PX4 SITL and Flightmare), per axis, at the block's rate f = 1/Δt:
//!
//! ```text
//! σ_d   = σ_density · √f                                  white noise, per sample
//! φ     = exp(−Δt / τ_b)
//! σ_b,d = √(σ_walk² τ_b / 2 · (1 − exp(−2 Δt / τ_b)))     bias random walk
//! b_k+1 = φ b_k + σ_b,d · n_k
//! y_k   = x_k + b_k+1 + σ_d · m_k + A sin(φ_vib,k + δ_axis)
//! ```
//!
//! with n, m independent standard normal draws from `ctx.rng`. x is the body rate
//! (gyro) or the specific force (accelerometer) of [`BodyState`], body FRD, so a
//! level body at rest reads accel (0, 0, −9.81). Defaults: the ADIS16448 figures of
//! RotorS (SIMULATION.md): gyro 3.39e-4 rad/s/√Hz, walk 3.88e-5 rad/s²/√Hz, τ 1000 s;
//! accel 4e-3 m/s²/√Hz, walk 6e-3 m/s³/√Hz, τ 300 s. For comparison the MPU6000
//! datasheet (the CC3D's IMU) gives 0.005 °/s/√Hz = 8.7e-5 rad/s/√Hz and 400 µg/√Hz
//! = 3.9e-3 m/s²/√Hz, so the ADIS gyro figure is the conservative one.
//!
//! Vibration: a sinusoid at the mean rotor frequency times `vibration_harmonic`
//! (imbalance: 1 per revolution), amplitude per axis; the phase advances by
//! ω̄ Δt each sample (a state of the model, wrapped to [0, 2π)), axis phase offsets
//! 0, 2π/3, 4π/3. At 200 Hz this aliases, as vibration on a real IMU does.
//! Amplitudes are assumptions (no measurement in the thesis); tune them to a log.
//!
//! Ports: in `state` ([`BodyState`]); out `imu` ([`ImuSample`]: `imu.gyro.x`, ...,
//! `imu.accel.z`). Before the first state nothing is published.
//!
//! Safe behaviour: a non-finite state is rejected (counted in `rejected`) and the
//! last good sample is published again.
//!
//! Faults (parameter `faults`, [`crate::fault`], docs/faults.md), applied to the
//! published sample while the noise model runs on unchanged (the same random draws as
//! without faults): `nan` publishes NaN on all six axes (a garbled bus read),
//! `freeze` repeats the last sample published before the window bit for bit (a stuck
//! FIFO), `gyro_bias` adds `value` rad/s to the gyro (default (0.02, 0.02, 0.02),
//! 1.1 °/s per axis: a bias step after a temperature jump or a knock), `accel_bias` adds
//! `value` m/s² to the accelerometer (default (0.3, 0.3, 0.3)).

use super::fault::Schedule;
use super::rotor_vibration::RotorVibration;
use super::{finite_state, gauss3};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{BodyState, Health, ImuSample};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::Vector3;
use std::f64::consts::TAU;

const STATE: In<BodyState> = In::new(0, "state", "Plant truth").required();
const REJECTED: Counter = Counter::new(0, "rejected", "non-finite states rejected");
const HEALTH: Out<Health> = Out::health(1, &[REJECTED.spec()]);
const IMU: Out<ImuSample> = Out::new(0, "imu", "Gyro (rad/s) and accelerometer (m/s^2), body FRD");

const fn nonneg(
    name: &'static str,
    max: f64,
    default: &'static str,
    unit: &'static str,
    doc: &'static str,
) -> ParamSpec {
    ParamSpec::new(name, ParamKind::Float { min: 0.0, max }, unit)
        .default(default)
        .doc(doc)
}

pub const SPEC: BlockSpec = BlockSpec {
    kind: "imu_sensor",
    doc: "Simulated MEMS IMU: body rates and specific force (FRD) with white noise, Gauss-Markov \
          bias walk (RotorS model, ADIS16448 defaults) and motor vibration.",
    inputs: &[STATE.spec()],
    outputs: &[IMU.spec(), HEALTH.spec()],
    params: &[
        nonneg(
            "gyro_noise_density",
            1.0,
            "3.39e-4",
            "rad/s/sqrt(Hz)",
            "gyro white noise density",
        ),
        nonneg(
            "gyro_random_walk",
            1.0,
            "3.88e-5",
            "rad/s^2/sqrt(Hz)",
            "gyro bias random walk",
        ),
        ParamSpec::new(
            "gyro_bias_tau",
            ParamKind::Float { min: 1.0, max: 1e9 },
            "s",
        )
        .default("1000.0")
        .doc("gyro bias correlation time"),
        nonneg(
            "gyro_bias0",
            1.0,
            "0.0",
            "rad/s",
            "std of the turn-on gyro bias (RotorS: 0.0087)",
        ),
        nonneg(
            "accel_noise_density",
            10.0,
            "4.0e-3",
            "m/s^2/sqrt(Hz)",
            "accelerometer white noise density",
        ),
        nonneg(
            "accel_random_walk",
            10.0,
            "6.0e-3",
            "m/s^3/sqrt(Hz)",
            "accelerometer bias random walk",
        ),
        ParamSpec::new(
            "accel_bias_tau",
            ParamKind::Float { min: 1.0, max: 1e9 },
            "s",
        )
        .default("300.0")
        .doc("accelerometer bias correlation time"),
        nonneg(
            "accel_bias0",
            10.0,
            "0.0",
            "m/s^2",
            "std of the turn-on accelerometer bias (RotorS: 0.196)",
        ),
        ParamSpec::new(
            "gyro_vibration",
            ParamKind::Vec3 {
                min: 0.0,
                max: 10.0,
            },
            "rad/s",
        )
        .default("(0.01, 0.01, 0.005)")
        .doc("vibration amplitude per body axis (assumed)"),
        ParamSpec::new(
            "accel_vibration",
            ParamKind::Vec3 {
                min: 0.0,
                max: 100.0,
            },
            "m/s^2",
        )
        .default("(0.2, 0.2, 0.5)")
        .doc("vibration amplitude per body axis (assumed)"),
        ParamSpec::new(
            "vibration_harmonic",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "1",
        )
        .default("1.0")
        .doc("vibration frequency / mean rotor frequency"),
        ParamSpec::new(
            "vibration_model",
            ParamKind::Str {
                choices: &["mean", "rotors"],
            },
            "1",
        )
        .default("\"mean\"")
        .doc("mean: one sinusoid at the mean rotor speed; rotors: one per rotor, amplitude ~ speed^2, random phases per flight (sim/rotor_vibration.rs)"),
        super::fault::param(
            "fault windows (docs/faults.md): nan, freeze, gyro_bias (value rad/s), accel_bias (value m/s^2)",
        ),
    ],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 200,
    build,
    portable: true,
};

/// Noise of one sensor (3 axes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisNoise {
    /// Per-sample white noise σ_d.
    pub sigma: f64,
    /// Bias decay φ per sample.
    pub phi: f64,
    /// Per-sample bias driving noise σ_b,d.
    pub sigma_bias: f64,
    /// Vibration amplitude per axis.
    pub vibration: Vector3<f64>,
}

impl AxisNoise {
    /// The discrete coefficients of the module doc at sample period `dt`.
    pub fn new(density: f64, walk: f64, tau: f64, dt: f64, vibration: Vector3<f64>) -> Self {
        Self {
            sigma: density / dt.sqrt(),
            phi: libm::exp(-dt / tau),
            sigma_bias: (walk * walk * tau / 2.0 * (1.0 - libm::exp(-2.0 * dt / tau))).sqrt(),
            vibration,
        }
    }
}

/// Fault kinds of the IMU (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImuFault {
    Nan,
    Freeze,
    GyroBias,
    AccelBias,
}

const FAULT_KINDS: &[(&str, ImuFault, Vector3<f64>)] = &[
    ("nan", ImuFault::Nan, Vector3::new(0.0, 0.0, 0.0)),
    ("freeze", ImuFault::Freeze, Vector3::new(0.0, 0.0, 0.0)),
    (
        "gyro_bias",
        ImuFault::GyroBias,
        Vector3::new(0.02, 0.02, 0.02),
    ),
    (
        "accel_bias",
        ImuFault::AccelBias,
        Vector3::new(0.3, 0.3, 0.3),
    ),
];

/// The IMU model.
pub struct ImuSensor {
    pub gyro: AxisNoise,
    pub accel: AxisNoise,
    pub gyro_bias: Vector3<f64>,
    pub accel_bias: Vector3<f64>,
    gyro_bias0: f64,
    accel_bias0: f64,
    initialised: bool,
    harmonic: f64,
    dt: f64,
    /// Vibration phase, rad, in [0, 2π).
    pub phase: f64,
    /// Per-rotor vibration (`vibration_model: "rotors"`): Some(None) until the first sample.
    pub rotors: Option<Option<RotorVibration>>,
    last: Option<ImuSample>,
    /// Non-finite states rejected.
    pub rejected: u64,
    /// Fault windows.
    pub faults: Schedule<ImuFault>,
    /// The last sample published (faults included), repeated by `freeze`.
    published: Option<ImuSample>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let dt = ctx.period_s();
    Ok(Box::new(ImuSensor {
        gyro: AxisNoise::new(
            p.f64("gyro_noise_density")?,
            p.f64("gyro_random_walk")?,
            p.f64("gyro_bias_tau")?,
            dt,
            p.vec3("gyro_vibration")?,
        ),
        accel: AxisNoise::new(
            p.f64("accel_noise_density")?,
            p.f64("accel_random_walk")?,
            p.f64("accel_bias_tau")?,
            dt,
            p.vec3("accel_vibration")?,
        ),
        gyro_bias0: p.f64("gyro_bias0")?,
        accel_bias0: p.f64("accel_bias0")?,
        harmonic: p.f64("vibration_harmonic")?,
        rotors: (p.string("vibration_model")? == "rotors").then_some(None),
        faults: Schedule::from_params(p, ctx, FAULT_KINDS)?,
        ..ImuSensor::new(
            AxisNoise::new(0.0, 0.0, 1.0, dt, Vector3::zeros()),
            AxisNoise::new(0.0, 0.0, 1.0, dt, Vector3::zeros()),
            dt,
        )
    }))
}

const AXIS_PHASE: [f64; 3] = [0.0, TAU / 3.0, 2.0 * TAU / 3.0];

impl ImuSensor {
    pub fn new(gyro: AxisNoise, accel: AxisNoise, dt: f64) -> Self {
        Self {
            gyro,
            accel,
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
            gyro_bias0: 0.0,
            accel_bias0: 0.0,
            initialised: false,
            harmonic: 1.0,
            dt,
            phase: 0.0,
            rotors: None,
            last: None,
            rejected: 0,
            faults: Schedule::default(),
            published: None,
        }
    }

    /// The sample to publish at `tick`: `clean` with the active faults applied.
    pub fn faulted(&mut self, clean: ImuSample, tick: u64) -> ImuSample {
        let f = &self.faults;
        let mut out = clean;
        if let Some(w) = f.active(ImuFault::GyroBias, tick) {
            out.gyro += w.value;
        }
        if let Some(w) = f.active(ImuFault::AccelBias, tick) {
            out.accel += w.value;
        }
        if f.active(ImuFault::Freeze, tick).is_some()
            && let Some(p) = self.published
        {
            out = p;
        }
        if f.active(ImuFault::Nan, tick).is_some() {
            out = ImuSample {
                gyro: Vector3::repeat(f64::NAN),
                accel: Vector3::repeat(f64::NAN),
            };
        }
        self.published = Some(out);
        out
    }

    fn vib(&self, amp: &Vector3<f64>) -> Vector3<f64> {
        let [a, b, c] = AXIS_PHASE;
        Vector3::new(
            amp.x * libm::sin(self.phase + a),
            amp.y * libm::sin(self.phase + b),
            amp.z * libm::sin(self.phase + c),
        )
    }

    /// One sample from the truth `s`; `None` before the first good state.
    pub fn sample(&mut self, s: &BodyState, rng: &mut impl rand::Rng) -> Option<ImuSample> {
        if !finite_state(s) {
            self.rejected += 1;
            return self.last;
        }
        if !self.initialised {
            self.gyro_bias = gauss3(rng) * self.gyro_bias0;
            self.accel_bias = gauss3(rng) * self.accel_bias0;
            self.initialised = true;
        }
        self.gyro_bias = self.gyro_bias * self.gyro.phi + gauss3(rng) * self.gyro.sigma_bias;
        self.accel_bias = self.accel_bias * self.accel.phi + gauss3(rng) * self.accel.sigma_bias;
        if let Some(r) = self.rotors {
            return Some(self.sample_rotors(s, r.is_none(), rng));
        }
        let out = ImuSample {
            gyro: s.w_body
                + self.gyro_bias
                + gauss3(rng) * self.gyro.sigma
                + self.vib(&self.gyro.vibration),
            accel: s.f_body
                + self.accel_bias
                + gauss3(rng) * self.accel.sigma
                + self.vib(&self.accel.vibration),
        };
        let mean_rotor = s.rotor_speed.iter().sum::<f64>() / 4.0;
        self.phase = (self.phase + mean_rotor * self.harmonic * self.dt).rem_euclid(TAU);
        self.last = Some(out);
        Some(out)
    }
}

impl ImuSensor {
    /// [`Self::sample`] with the per-rotor vibration (after the bias update).
    fn sample_rotors(&mut self, s: &BodyState, first: bool, rng: &mut impl rand::Rng) -> ImuSample {
        let mut v = match self.rotors {
            Some(Some(v)) if !first => v,
            _ => RotorVibration::start(&s.rotor_speed, self.harmonic, self.dt, rng),
        };
        let out = ImuSample {
            gyro: s.w_body
                + self.gyro_bias
                + gauss3(rng) * self.gyro.sigma
                + v.at(&s.rotor_speed, &self.gyro.vibration),
            accel: s.f_body
                + self.accel_bias
                + gauss3(rng) * self.accel.sigma
                + v.at(&s.rotor_speed, &self.accel.vibration),
        };
        v.advance(&s.rotor_speed);
        self.rotors = Some(Some(v));
        self.last = Some(out);
        out
    }
}

impl Block for ImuSensor {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let Some(s) = io.read(STATE) else {
            return;
        };
        let s = *s;
        if let Some(clean) = self.sample(&s, ctx.rng) {
            let out = self.faulted(clean, ctx.tick);
            io.write(IMU, out);
        }
        io.count_to(REJECTED, self.rejected);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn level() -> BodyState {
        BodyState {
            f_body: Vector3::new(0.0, 0.0, -9.81),
            w_body: Vector3::new(0.1, -0.2, 0.3),
            ..Default::default()
        }
    }

    fn stats(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, var.sqrt())
    }

    #[test]
    fn discrete_coefficients() {
        let a = AxisNoise::new(3.39e-4, 3.88e-5, 1000.0, 0.005, Vector3::zeros());
        assert!((a.sigma - 3.39e-4 * 200f64.sqrt()).abs() < 1e-15);
        // for dt << tau the walk is sigma_walk * sqrt(dt)
        assert!((a.sigma_bias / (3.88e-5 * 0.005f64.sqrt()) - 1.0).abs() < 1e-5);
        assert!((a.phi - libm::exp(-0.005f64 / 1000.0)).abs() < 1e-15);
    }

    #[test]
    fn white_noise_matches_the_density() {
        let dt = 0.005;
        let g = AxisNoise::new(3.39e-4, 0.0, 1000.0, dt, Vector3::zeros());
        let a = AxisNoise::new(4e-3, 0.0, 300.0, dt, Vector3::zeros());
        let mut imu = ImuSensor::new(g, a, dt);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let s = level();
        let (mut gx, mut az) = (Vec::new(), Vec::new());
        for _ in 0..50_000 {
            let y = imu.sample(&s, &mut rng).unwrap();
            gx.push(y.gyro.x);
            az.push(y.accel.z);
        }
        let (m, sd) = stats(&gx);
        assert!((m - 0.1).abs() < 4.0 * g.sigma / 50_000f64.sqrt(), "{m}");
        assert!((sd / g.sigma - 1.0).abs() < 0.02, "{sd} vs {}", g.sigma);
        let (m, sd) = stats(&az);
        assert!((m + 9.81).abs() < 4.0 * a.sigma / 50_000f64.sqrt(), "{m}");
        assert!((sd / a.sigma - 1.0).abs() < 0.02, "{sd} vs {}", a.sigma);
    }

    #[test]
    fn bias_walk_increments_match() {
        let dt = 0.005;
        let g = AxisNoise::new(0.0, 3.88e-5, 1000.0, dt, Vector3::zeros());
        let mut imu = ImuSensor::new(g, AxisNoise::new(0.0, 0.0, 1.0, dt, Vector3::zeros()), dt);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let s = level();
        let mut inc = Vec::new();
        let mut prev = imu.gyro_bias.y;
        for _ in 0..50_000 {
            let y = imu.sample(&s, &mut rng).unwrap();
            // no white noise: the reading is truth + bias exactly
            assert_eq!(y.gyro.y, -0.2 + imu.gyro_bias.y);
            inc.push(imu.gyro_bias.y - g.phi * prev);
            prev = imu.gyro_bias.y;
        }
        let (_, sd) = stats(&inc);
        assert!(
            (sd / g.sigma_bias - 1.0).abs() < 0.02,
            "{sd} vs {}",
            g.sigma_bias
        );
    }

    #[test]
    fn vibration_is_a_sinusoid_at_the_rotor_frequency() {
        let dt = 0.005;
        let amp = Vector3::new(0.0, 0.0, 0.5);
        let mut imu = ImuSensor::new(
            AxisNoise::new(0.0, 0.0, 1.0, dt, Vector3::zeros()),
            AxisNoise::new(0.0, 0.0, 1.0, dt, amp),
            dt,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut s = level();
        let w = TAU * 37.0; // 37 Hz rotor
        s.rotor_speed = [w; 4];
        for k in 0..100 {
            let y = imu.sample(&s, &mut rng).unwrap();
            let expect =
                -9.81 + 0.5 * libm::sin((w * dt * k as f64).rem_euclid(TAU) + AXIS_PHASE[2]);
            assert!(
                (y.accel.z - expect).abs() < 1e-9,
                "{k}: {} {expect}",
                y.accel.z
            );
        }
    }

    #[test]
    fn same_seed_same_bits_and_nan_held() {
        let dt = 0.005;
        let mk = || {
            ImuSensor::new(
                AxisNoise::new(3.39e-4, 3.88e-5, 1000.0, dt, Vector3::new(0.01, 0.01, 0.0)),
                AxisNoise::new(4e-3, 6e-3, 300.0, dt, Vector3::new(0.2, 0.2, 0.5)),
                dt,
            )
        };
        let (mut a, mut b) = (mk(), mk());
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
        let mut s = level();
        s.rotor_speed = [1000.0; 4];
        for _ in 0..1000 {
            assert_eq!(a.sample(&s, &mut ra), b.sample(&s, &mut rb));
        }
        let good = a.sample(&s, &mut ra);
        s.w_body.x = f64::NAN;
        assert_eq!(a.sample(&s, &mut ra), good);
        assert_eq!(a.rejected, 1);
    }

    #[test]
    fn faults_change_only_their_window_and_keep_the_noise_stream() {
        let dt = 0.005;
        let mk = |faults: &str| {
            let mut imu = ImuSensor::new(
                AxisNoise::new(3.39e-4, 3.88e-5, 1000.0, dt, Vector3::new(0.01, 0.01, 0.0)),
                AxisNoise::new(4e-3, 6e-3, 300.0, dt, Vector3::new(0.2, 0.2, 0.5)),
                dt,
            );
            let specs: Vec<crate::fault::FaultSpec> = ron::from_str(faults).unwrap();
            imu.faults = Schedule::new(&specs, 200, FAULT_KINDS).unwrap();
            imu
        };
        // ticks = releases at 200 Hz: NaN for k in [10, 15), freeze [30, 40), gyro bias
        // step from 50 on (default 0.02 rad/s), accel bias [60, 70) of (0, 0, 1) m/s^2
        let mut f = mk("[(kind: \"nan\", at: 0.05, duration: 0.025), \
                        (kind: \"freeze\", at: 0.15, duration: 0.05), \
                        (kind: \"gyro_bias\", at: 0.25), \
                        (kind: \"accel_bias\", at: 0.3, duration: 0.05, value: (0.0, 0.0, 1.0))]");
        let mut n = mk("[]");
        let (mut rf, mut rn) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let mut s = level();
        s.rotor_speed = [1000.0; 4];
        let mut frozen = None;
        for k in 0..100u64 {
            let clean = n.sample(&s, &mut rn).unwrap();
            let cf = f.sample(&s, &mut rf).unwrap();
            assert_eq!(cf, clean, "{k}: the noise model draws the same numbers");
            let y = f.faulted(cf, k);
            match k {
                10..15 => assert!(y.gyro.iter().chain(y.accel.iter()).all(|v| v.is_nan())),
                29 => frozen = Some(y),
                30..40 => assert_eq!(Some(y), frozen, "{k}: bit for bit the sample of k = 29"),
                50.. => {
                    assert_eq!(y.gyro, clean.gyro + Vector3::repeat(0.02), "{k}");
                    let a = if (60..70).contains(&k) { 1.0 } else { 0.0 };
                    assert_eq!(y.accel, clean.accel + Vector3::new(0.0, 0.0, a), "{k}");
                }
                _ => assert_eq!(y, clean, "{k}: no fault, no change"),
            }
        }
    }
}
