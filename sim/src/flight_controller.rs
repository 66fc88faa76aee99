//! `flight_controller`: what a commercial flight controller (the CC3D Revo with
//! LibrePilot of 3.2.3, Betaflight boards on DART-2.x) does in angle mode: it only
//! stabilises the attitude (thesis 3.2.3-3.2.4, Fig. 4.2 "low-level module").
//!
//! RC decoding (the shared channel map [`channel`], `RcChannels.us`, centre 1500,
//! ±500 µs full scale, a value above centre = a positive `AttitudeCommand` component;
//! [`channel::stick`], [`channel::thrust`]):
//!
//! ```text
//! φ_ref = clamp((us[0] − 1500) / 500, ±1) · max_angle        roll, + right side down
//! θ_ref = clamp((us[1] − 1500) / 500, ±1) · max_angle        pitch, + nose up
//! u     = clamp((us[2] − 1000) / 1000, 0, 1)                 throttle
//! r_ref = clamp((us[3] − 1500) / 500, ±1) · max_yaw_rate     yaw rate about z_body (down), + nose right
//! ```
//!
//! Cascade (angles are the FC's own roll/pitch: ZYX Euler angles of q_ned_body, the
//! body attitude in NED = the fixed frame rotated by `frames::r_fixed_ned`):
//!
//! ```text
//! ω_sp   = (k_a (φ_ref − φ), k_a (θ_ref − θ), r_ref),  |ω_sp,x|, |ω_sp,y| <= max_rate
//! α      = k_p (ω_sp − ω) + k_i ∫(ω_sp − ω) dt − k_d dω/dt   (per axis, I clamped)
//! τ      = J α                                               (J of the FC's airframe preset)
//! T_c    = u · 4 T_max        (/ cos tilt if tilt_compensation; off by default, like angle mode)
//! T      = A⁻¹ (T_c, τ_x, τ_y, τ_z)                           X mixer, A from the rotor layout
//! u_i    = T_i / T_max                                       (thrust linear in throttle)
//! ```
//!
//! Desaturation: if a motor would exceed 1 all are lowered, if one would go below 0
//! all are raised (attitude before collective), then clipped to [0, 1] (counted in
//! `saturated`). Below `idle_throttle` the motors stop and the integrators reset
//! (disarmed on the ground). Gains: angle P 6 /s and rate P 15 /s tuned here against
//! the `quadrotor` plant (a roll step settles in < 0.5 s with < 10 % overshoot);
//! AirSim SimpleFlight uses angle P 2.5 and a rate limit of 2.5 rad/s (the default
//! `max_rate` here), in normalised units.
//!
//! The yaw gains (`yaw_p` 10 /s, `yaw_i` 20 /s²) make the yaw loop about as stiff as
//! roll in physical units, which a real board's is not: Betaflight computes every axis's
//! rate PID in normalised mix units with one scale (`pid.c`, `pidInitConfig`:
//! `Kp[axis] = PTERM_SCALE · P8[axis]`) and its Quad-X mixer gives every motor ±1 on roll,
//! pitch and yaw, so one unit of output is a roll torque 4 d T_max but a yaw torque
//! 4 c_m T_max. The same tune in this block's units (α = k e, inverted with the preset's
//! c_m) is `yaw_p = rate_p (P_yaw/P_roll) (c_m/d) (J_x/J_z)` (`yaw_i` likewise with the I
//! gains): 2.57 /s and 0.61 /s² for `dart2` and Betaflight 3.x's default ratios (P 70/44,
//! I 45/40). The thesis profile of chapter 5 flies such a yaw (docs/simulator.md).
//!
//! The RC link is part of the loop: the FC reads the latest `rc` sample (44 Hz PPM
//! or 100 Hz SBUS through the decoder blocks) and holds it between frames. Before the
//! first frame it holds level with the airframe's hover throttle. A frame with the
//! failsafe flag set, or a last frame older than `rx_timeout` (0.3 s: Betaflight's
//! signal-loss detection; a PPM receiver that stops sending is a lost signal), levels
//! the attitude with `failsafe_throttle` (Betaflight's stage 2
//! with `failsafe_procedure` DROP when it is 0, the default). With
//! `failsafe_landing_time` > 0 it is Betaflight's LANDING procedure (4.3+,
//! `failsafe_landing_time`): level at `failsafe_throttle` (set it below the hover
//! throttle: a slow descent), and once the failsafe has lasted that long the motors
//! stop and stay stopped for the rest of the run (disarmed: Betaflight needs a re-arm);
//! a failsafe that clears earlier hands the sticks back.
//!
//! Ports: in `rc` ([`RcChannels`]), in `state` ([`BodyState`]: its gyro and attitude
//! are the truth plus optional white noise `gyro_noise`, `attitude_noise`, since the
//! real FC has its own IMU and filter); out `motors` ([`MotorCommands`],
//! `motors.throttle.0`..`3`).
//!
//! Safe behaviour: a non-finite state is rejected (counted in `rejected`) and the
//! last motor commands are held; RC values are integers and always clamped.

use super::airframe::{Airframe, PRESETS, SPIN};
use super::{finite_state, gauss, gauss3};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::channel;
use dart_framework::msg::frames::r_fixed_ned;
use dart_framework::msg::{BodyState, Health, MotorCommands, RcChannels};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Matrix4, UnitQuaternion, Vector3, Vector4};

const RC: In<RcChannels> = In::new(0, "rc", "Decoded RC channels (held between frames)").required();
const STATE: In<BodyState> =
    In::new(1, "state", "Plant truth: the FC's own gyro and attitude").required();
const MOTORS: Out<MotorCommands> = Out::new(0, "motors", "Normalised throttle per rotor");
const REJECTED: Counter = Counter::new(0, "rejected", "non-finite states rejected (motors held)");
const HEALTH: Out<Health> = Out::health(1, &[REJECTED.spec()]);

const fn gain(
    name: &'static str,
    default: &'static str,
    unit: &'static str,
    doc: &'static str,
) -> ParamSpec {
    ParamSpec::new(
        name,
        ParamKind::Float {
            min: 0.0,
            max: 1000.0,
        },
        unit,
    )
    .default(default)
    .doc(doc)
}

pub const SPEC: BlockSpec = BlockSpec {
    kind: "flight_controller",
    doc: "Simulated commercial flight controller in angle mode: RC channels -> angle P -> rate PID \
          -> torques -> X mixer -> motor throttles (thesis 3.2.3 low level).",
    inputs: &[RC.spec(), STATE.spec()],
    outputs: &[MOTORS.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("preset", ParamKind::Str { choices: PRESETS }, "1")
            .default("\"dart2\"")
            .doc("airframe the FC is tuned for (inertia, mixer, max thrust)"),
        ParamSpec::new(
            "max_angle",
            ParamKind::Float {
                min: 0.01,
                max: 1.5,
            },
            "rad",
        )
        .default("0.5235987755982988")
        .doc("roll/pitch at full stick (30 deg), also the tilt limit"),
        ParamSpec::new(
            "max_yaw_rate",
            ParamKind::Float {
                min: 0.01,
                max: 20.0,
            },
            "rad/s",
        )
        .default("3.490658503988659")
        .doc("yaw rate at full stick (200 deg/s)"),
        gain("angle_p", "6.0", "1/s", "angle error -> rate set-point"),
        ParamSpec::new(
            "max_rate",
            ParamKind::Float {
                min: 0.01,
                max: 50.0,
            },
            "rad/s",
        )
        .default("2.5")
        .doc("roll/pitch rate set-point limit (AirSim SimpleFlight)"),
        gain(
            "rate_p",
            "15.0",
            "1/s",
            "roll/pitch rate P (angular acceleration per rate error)",
        ),
        gain("rate_i", "5.0", "1/s^2", "roll/pitch rate I"),
        gain(
            "rate_d",
            "0.0",
            "1",
            "roll/pitch rate D (on the measurement)",
        ),
        gain("yaw_p", "10.0", "1/s", "yaw rate P"),
        gain("yaw_i", "20.0", "1/s^2", "yaw rate I"),
        gain(
            "i_limit",
            "20.0",
            "rad/s^2",
            "bound of each integral contribution",
        ),
        ParamSpec::new("tilt_compensation", ParamKind::Bool, "1")
            .default("false")
            .doc("divide the collective by cos(tilt) (angle mode does not)"),
        ParamSpec::new(
            "idle_throttle",
            ParamKind::Float { min: 0.0, max: 0.5 },
            "1",
        )
        .default("0.02")
        .doc("below this throttle the motors stop and the integrators reset"),
        ParamSpec::new(
            "failsafe_throttle",
            ParamKind::Float { min: 0.0, max: 1.0 },
            "1",
        )
        .default("0.0")
        .doc("throttle while the RC frame reports failsafe (Betaflight stage 2: drop)"),
        ParamSpec::new(
            "failsafe_landing_time",
            ParamKind::Float {
                min: 0.0,
                max: 600.0,
            },
            "s",
        )
        .default("0.0")
        .doc("failsafe this long: motors off and disarmed (Betaflight LANDING); 0 = hold failsafe_throttle while it lasts"),
        ParamSpec::new(
            "rx_timeout",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "s",
        )
        .default("0.3")
        .doc("an RC frame older than this is a lost signal: failsafe (Betaflight's 300 ms); 0 = hold the last frame"),
        ParamSpec::new(
            "gyro_noise",
            ParamKind::Float { min: 0.0, max: 1.0 },
            "rad/s",
        )
        .default("0.0")
        .doc("white noise std added to the truth body rates"),
        ParamSpec::new(
            "attitude_noise",
            ParamKind::Float { min: 0.0, max: 0.5 },
            "rad",
        )
        .default("0.0")
        .doc("white noise std of the FC's roll/pitch estimate"),
    ],
    rates: RateSpec::Range {
        min: 100,
        max: 8000,
    },
    default_rate: 500,
    build,
    portable: true,
};

/// Gains and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FcConfig {
    pub max_angle: f64,
    pub max_yaw_rate: f64,
    pub angle_p: f64,
    pub max_rate: f64,
    pub rate_p: f64,
    pub rate_i: f64,
    pub rate_d: f64,
    pub yaw_p: f64,
    pub yaw_i: f64,
    pub i_limit: f64,
    pub tilt_compensation: bool,
    pub idle_throttle: f64,
    pub failsafe_throttle: f64,
    pub gyro_noise: f64,
    pub attitude_noise: f64,
}

impl Default for FcConfig {
    fn default() -> Self {
        Self {
            max_angle: 30f64.to_radians(),
            max_yaw_rate: 200f64.to_radians(),
            angle_p: 6.0,
            max_rate: 2.5,
            rate_p: 15.0,
            rate_i: 5.0,
            rate_d: 0.0,
            yaw_p: 10.0,
            yaw_i: 20.0,
            i_limit: 20.0,
            tilt_compensation: false,
            idle_throttle: 0.02,
            failsafe_throttle: 0.0,
            gyro_noise: 0.0,
            attitude_noise: 0.0,
        }
    }
}

/// Pilot references decoded from the channels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sticks {
    pub roll: f64,
    pub pitch: f64,
    pub throttle: f64,
    pub yaw_rate: f64,
}

/// The flight controller.
pub struct FlightController {
    pub cfg: FcConfig,
    af: Airframe,
    mix: Matrix4<f64>,
    dt: f64,
    integral: Vector3<f64>,
    prev_w: Option<Vector3<f64>>,
    q_ned_fixed: UnitQuaternion<f64>,
    last: MotorCommands,
    /// Non-finite states rejected.
    pub rejected: u64,
    /// Releases in which a motor command had to be clipped.
    pub saturated: u64,
    /// Ticks of continuous failsafe after which the motors stop for good (0: never).
    pub landing_ticks: u64,
    /// Age in ticks after which the last RC frame counts as a lost signal (0: never).
    pub rx_timeout_ticks: u64,
    /// Tick at which the current failsafe began.
    failsafe_since: Option<u64>,
    /// Motors stopped for good after a failsafe landing.
    pub disarmed: bool,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let af = Airframe::preset(&p.string("preset")?)
        .ok_or_else(|| ParamError::new("preset", "unknown preset"))?;
    let cfg = FcConfig {
        max_angle: p.f64("max_angle")?,
        max_yaw_rate: p.f64("max_yaw_rate")?,
        angle_p: p.f64("angle_p")?,
        max_rate: p.f64("max_rate")?,
        rate_p: p.f64("rate_p")?,
        rate_i: p.f64("rate_i")?,
        rate_d: p.f64("rate_d")?,
        yaw_p: p.f64("yaw_p")?,
        yaw_i: p.f64("yaw_i")?,
        i_limit: p.f64("i_limit")?,
        tilt_compensation: p.bool("tilt_compensation")?,
        idle_throttle: p.f64("idle_throttle")?,
        failsafe_throttle: p.f64("failsafe_throttle")?,
        gyro_noise: p.f64("gyro_noise")?,
        attitude_noise: p.f64("attitude_noise")?,
    };
    let landing = p.f64("failsafe_landing_time")?;
    let rx_timeout = p.f64("rx_timeout")?;
    FlightController::new(af, cfg, ctx.period_s())
        .map(|mut f| {
            f.landing_ticks = (landing * ctx.base_hz as f64).round() as u64;
            f.rx_timeout_ticks = (rx_timeout * ctx.base_hz as f64).round() as u64;
            Box::new(f) as Box<dyn Block>
        })
        .ok_or_else(|| ParamError::new("preset", "the mixer of this airframe is singular"))
}

impl FlightController {
    pub fn new(af: Airframe, cfg: FcConfig, dt: f64) -> Option<Self> {
        let r = af.rotor_positions();
        let mut a = Matrix4::zeros();
        for (i, (ri, si)) in r.iter().zip(SPIN).enumerate() {
            a.set_column(i, &Vector4::new(1.0, -ri.y, ri.x, si * af.moment_constant));
        }
        let mix = a.try_inverse()?;
        let q_fixed_ned = UnitQuaternion::from_rotation_matrix(&r_fixed_ned());
        Some(Self {
            cfg,
            af,
            mix,
            dt,
            integral: Vector3::zeros(),
            prev_w: None,
            q_ned_fixed: q_fixed_ned.inverse(),
            last: MotorCommands::default(),
            rejected: 0,
            saturated: 0,
            landing_ticks: 0,
            rx_timeout_ticks: 0,
            failsafe_since: None,
            disarmed: false,
        })
    }

    /// Decodes the channel map of the module doc (failsafe: level, failsafe throttle).
    pub fn sticks(&self, rc: Option<&RcChannels>) -> Sticks {
        match rc {
            None => Sticks {
                throttle: self.af.hover_throttle(),
                ..Default::default()
            },
            Some(rc) if rc.failsafe => Sticks {
                throttle: self.cfg.failsafe_throttle,
                ..Default::default()
            },
            Some(rc) => Sticks {
                roll: channel::stick(rc.us[channel::ROLL]) * self.cfg.max_angle,
                pitch: channel::stick(rc.us[channel::PITCH]) * self.cfg.max_angle,
                throttle: channel::thrust(rc.us[channel::THROTTLE]),
                yaw_rate: channel::stick(rc.us[channel::YAW]) * self.cfg.max_yaw_rate,
            },
        }
    }

    /// One control period.
    pub fn update(
        &mut self,
        rc: Option<&RcChannels>,
        s: &BodyState,
        rng: &mut impl rand::Rng,
    ) -> MotorCommands {
        if !finite_state(s) {
            self.rejected += 1;
            return self.last;
        }
        let st = self.sticks(rc);
        let c = self.cfg;
        let w = s.w_body + gauss3(rng) * c.gyro_noise;
        let q_ned_body = self.q_ned_fixed * s.q_fixed_body;
        let (roll, pitch, _) = q_ned_body.euler_angles();
        let roll = roll + gauss(rng) * c.attitude_noise;
        let pitch = pitch + gauss(rng) * c.attitude_noise;
        if st.throttle < c.idle_throttle {
            self.integral = Vector3::zeros();
            self.prev_w = None;
            self.last = MotorCommands::default();
            return self.last;
        }
        let sp = Vector3::new(
            (c.angle_p * (st.roll - roll)).clamp(-c.max_rate, c.max_rate),
            (c.angle_p * (st.pitch - pitch)).clamp(-c.max_rate, c.max_rate),
            st.yaw_rate,
        );
        let e = sp - w;
        let ki = Vector3::new(c.rate_i, c.rate_i, c.yaw_i);
        let kp = Vector3::new(c.rate_p, c.rate_p, c.yaw_p);
        for ((integ, k), err) in self.integral.iter_mut().zip(ki.iter()).zip(e.iter()) {
            if *k > 0.0 {
                let lim = c.i_limit / k;
                *integ = (*integ + err * self.dt).clamp(-lim, lim);
            }
        }
        let dw = self.prev_w.map_or(Vector3::zeros(), |p| (w - p) / self.dt);
        self.prev_w = Some(w);
        let mut alpha = kp.component_mul(&e) + ki.component_mul(&self.integral);
        alpha.x -= c.rate_d * dw.x;
        alpha.y -= c.rate_d * dw.y;
        let tau = alpha.component_mul(&self.af.inertia);
        let mut collective = st.throttle * 4.0 * self.af.max_thrust;
        if c.tilt_compensation {
            let tilt_cos = (s.q_fixed_body * Vector3::z()).dot(&-Vector3::y());
            collective /= tilt_cos.max(0.5);
        }
        let t = self.mix * Vector4::new(collective, tau.x, tau.y, tau.z);
        let mut u = [0.0; 4];
        for (ui, ti) in u.iter_mut().zip(t.iter()) {
            *ui = ti / self.af.max_thrust;
        }
        let hi = u.iter().cloned().fold(f64::MIN, f64::max);
        let lo = u.iter().cloned().fold(f64::MAX, f64::min);
        let shift = if hi > 1.0 {
            1.0 - hi
        } else if lo < 0.0 {
            -lo
        } else {
            0.0
        };
        if shift != 0.0 {
            self.saturated += 1;
        }
        for ui in u.iter_mut() {
            *ui = (*ui + shift).clamp(0.0, 1.0);
        }
        self.last = MotorCommands { throttle: u };
        self.last
    }
}

impl FlightController {
    /// Betaflight's signal-loss detection: the frame `rc` published at `published`,
    /// seen at `tick`, counts as failsafe once it is older than `rx_timeout_ticks`
    /// (a receiver that stops sending, as PPM does, is a lost signal, not held sticks).
    pub fn signal_loss(&self, mut rc: RcChannels, published: u64, tick: u64) -> RcChannels {
        if self.rx_timeout_ticks > 0 && tick.saturating_sub(published) > self.rx_timeout_ticks {
            rc.failsafe = true;
        }
        rc
    }

    /// The failsafe landing of the module doc: `m` until the failsafe of `rc` has
    /// lasted `landing_ticks`, then motors off for good.
    pub fn landing(
        &mut self,
        rc: Option<&RcChannels>,
        m: MotorCommands,
        tick: u64,
    ) -> MotorCommands {
        let failsafe = rc.is_some_and(|r| r.failsafe);
        if !failsafe {
            self.failsafe_since = None;
        } else if self.failsafe_since.is_none() {
            self.failsafe_since = Some(tick);
        }
        if self.landing_ticks > 0
            && let Some(t0) = self.failsafe_since
            && tick.saturating_sub(t0) >= self.landing_ticks
        {
            self.disarmed = true;
        }
        if self.disarmed {
            self.integral = Vector3::zeros();
            self.prev_w = None;
            self.last = MotorCommands::default();
            return self.last;
        }
        m
    }
}

impl Block for FlightController {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let Some(s) = io.read(STATE) else {
            return;
        };
        let s = *s;
        let rc = io
            .read_stamped(RC)
            .map(|(r, t)| self.signal_loss(*r, t, ctx.tick));
        let m = self.update(rc.as_ref(), &s, ctx.rng);
        let m = self.landing(rc.as_ref(), m, ctx.tick);
        io.write(MOTORS, m);
        io.count_to(REJECTED, self.rejected);
    }
}

#[cfg(test)]
mod tests {
    use super::super::airframe::{DART1, DART2};
    use super::super::quadrotor::Quadrotor;
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn rc(roll: f64, pitch: f64, throttle: f64, yaw: f64) -> RcChannels {
        let mut r = RcChannels::default();
        r.us[0] = (1500.0 + 500.0 * roll).round() as u16;
        r.us[1] = (1500.0 + 500.0 * pitch).round() as u16;
        r.us[2] = (1000.0 + 1000.0 * throttle).round() as u16;
        r.us[3] = (1500.0 + 500.0 * yaw).round() as u16;
        r
    }

    /// Plant at 1 kHz, FC at 500 Hz, with the LET timing of the executor: the FC
    /// released at tick k reads the state published at k and its command is
    /// published at k + 2 ms; the plant released at k uses the latest command.
    pub(crate) fn closed_loop(
        af: Airframe,
        cfg: FcConfig,
        rc_of_t: impl Fn(f64) -> RcChannels,
        seconds: f64,
        mut log: impl FnMut(f64, &BodyState),
    ) -> (Quadrotor, FlightController) {
        let mut plant = Quadrotor::new(af, 0.001, 1, false, -1e9);
        let mut fc = FlightController::new(af, cfg, 0.002).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut state = plant.body_state();
        let mut pending: Option<(u64, [f64; 4])> = None;
        // 1 tick = 1 ms: seconds to ticks by the one conversion (the nearest tick)
        let time = dart_framework::time::TimeBase::new(1000).unwrap();
        let n = time.ticks(seconds).unwrap();
        for k in 0..n {
            if let Some((due, c)) = pending
                && due == k
            {
                plant.set_throttle(&c);
                pending = None;
            }
            if k % 2 == 0 {
                let r = rc_of_t(time.seconds(k));
                pending = Some((k + 2, fc.update(Some(&r), &state, &mut rng).throttle));
            }
            plant.advance();
            state = plant.body_state();
            log(time.seconds(k + 1), &state);
        }
        (plant, fc)
    }

    fn roll_of(s: &BodyState) -> (f64, f64, f64) {
        let q = UnitQuaternion::from_rotation_matrix(&r_fixed_ned()).inverse() * s.q_fixed_body;
        q.euler_angles()
    }

    #[test]
    fn decodes_the_channel_map() {
        let fc = FlightController::new(DART2, FcConfig::default(), 0.002).unwrap();
        let s = fc.sticks(Some(&rc(1.0, -0.5, 0.25, 0.5)));
        assert!((s.roll - 30f64.to_radians()).abs() < 1e-12);
        assert!((s.pitch + 15f64.to_radians()).abs() < 1e-12);
        assert!((s.throttle - 0.25).abs() < 1e-12);
        assert!((s.yaw_rate - 100f64.to_radians()).abs() < 1e-12);
        // beyond full scale: clamped (tilt limit)
        let mut r = rc(0.0, 0.0, 0.5, 0.0);
        r.us[0] = 2200;
        r.us[2] = 2500;
        let s = fc.sticks(Some(&r));
        assert!((s.roll - 30f64.to_radians()).abs() < 1e-12 && s.throttle == 1.0);
        r.failsafe = true;
        assert_eq!(fc.sticks(Some(&r)), Sticks::default());
        assert!((fc.sticks(None).throttle - DART2.hover_throttle()).abs() < 1e-15);
    }

    #[test]
    fn mixer_reproduces_the_wrench() {
        let fc = FlightController::new(DART1, FcConfig::default(), 0.002).unwrap();
        let w = Vector4::new(10.0, 0.1, -0.2, 0.03);
        let t = fc.mix * w;
        let r = DART1.rotor_positions();
        let mut back = Vector4::zeros();
        for ((ri, si), ti) in r.iter().zip(SPIN).zip(t.iter()) {
            back += Vector4::new(1.0, -ri.y, ri.x, si * DART1.moment_constant) * *ti;
        }
        assert!((back - w).norm() < 1e-12);
    }

    #[test]
    fn hover_throttle_keeps_altitude() {
        for af in [DART1, DART2] {
            let h = af.hover_throttle();
            let (p, _) = closed_loop(
                af,
                FcConfig::default(),
                |_| rc(0.0, 0.0, h, 0.0),
                5.0,
                |_, _| {},
            );
            // the RC quantisation (1 µs = 0.001 throttle) is the only error source
            let du = ((1000.0 * h).round() / 1000.0 - h).abs();
            let bound = 0.5 * du * 4.0 * af.max_thrust / af.mass * 25.0 + 1e-3;
            assert!(p.x.p.y.abs() < bound, "{} > {bound}", p.x.p.y);
            assert!(p.x.w.norm() < 1e-6);
        }
    }

    #[test]
    fn roll_step_settles_fast_without_overshoot() {
        // the pilot's 1/3 stick is quantised to 1667 µs: 167/500 of 30 deg
        let target = 167.0 / 500.0 * 30f64.to_radians();
        for af in [DART1, DART2] {
            let h = af.hover_throttle();
            let mut max: f64 = 0.0;
            let mut at_half = 0.0;
            let mut after = Vec::new();
            let mut settle = 0.0;
            closed_loop(
                af,
                FcConfig::default(),
                |t| rc(if t >= 0.1 { 1.0 / 3.0 } else { 0.0 }, 0.0, h, 0.0),
                1.6,
                |t, s| {
                    let (roll, pitch, _) = roll_of(s);
                    max = max.max(roll);
                    if (t - 0.6).abs() < 1e-9 {
                        at_half = roll;
                    }
                    if t > 0.6 {
                        after.push((roll, pitch));
                    }
                    if t > 0.1 && (roll - target).abs() > 0.05 * target {
                        settle = t - 0.1;
                    }
                },
            );
            eprintln!(
                "mass {}: overshoot {:.1} %, 5 % settling {:.3} s",
                af.mass,
                (max / target - 1.0) * 100.0,
                settle
            );
            assert!(
                max < 1.1 * target,
                "overshoot {} vs {}",
                max.to_degrees(),
                target.to_degrees()
            );
            assert!(
                (at_half - target).abs() < 0.05 * target,
                "{} at 0.5 s",
                at_half.to_degrees()
            );
            for (r, p) in after {
                assert!(
                    (r - target).abs() < 0.05 * target && p.abs() < 1e-3,
                    "{} {}",
                    r.to_degrees(),
                    p.to_degrees()
                );
            }
        }
    }

    #[test]
    fn rc_frames_at_44_hz_are_held_between_frames() {
        // the stick moves at t = 0.1 s but the PPM frame carrying it starts at the
        // next 44 Hz boundary, 5/44 = 0.1136 s, first seen by the FC release at
        // 0.114 s: the response is the same, 14 ms later
        let af = DART2;
        let h = af.hover_throttle();
        let target = 167.0 / 500.0 * 30f64.to_radians();
        let response = |framed: bool| {
            let frame = move |t: f64| if framed { (t * 44.0).floor() / 44.0 } else { t };
            let mut first_move = None;
            let mut at = 0.0;
            closed_loop(
                af,
                FcConfig::default(),
                |t| rc(if frame(t) >= 0.1 { 1.0 / 3.0 } else { 0.0 }, 0.0, h, 0.0),
                0.7,
                |t, s| {
                    let (roll, _, _) = roll_of(s);
                    if first_move.is_none() && roll > 1e-4 {
                        first_move = Some(t);
                    }
                    if (t - 0.65).abs() < 1e-9 {
                        at = roll;
                    }
                },
            );
            (first_move.unwrap_or(1.0), at)
        };
        let (t_direct, _) = response(false);
        let (t_framed, at) = response(true);
        assert!(
            (t_framed - t_direct - 0.014).abs() < 1.5e-3,
            "{t_direct} {t_framed}"
        );
        assert!((at - target).abs() < 0.05 * target, "{}", at.to_degrees());
    }

    #[test]
    fn positive_roll_moves_right_and_nose_down_moves_towards_the_marker() {
        let af = DART2;
        let h = af.hover_throttle();
        let (p, _) = closed_loop(
            af,
            FcConfig::default(),
            |_| rc(0.2, -0.2, h + 0.05, 0.0),
            1.5,
            |_, _| {},
        );
        assert!(p.x.p.x > 0.1, "{:?}", p.x.p); // +x_fixed with psi = 0
        assert!(p.x.p.z < -0.1, "{:?}", p.x.p); // towards the marker (the test plant starts at z = 0)
    }

    #[test]
    fn yaw_stick_turns_the_nose_right() {
        let af = DART2;
        let h = af.hover_throttle();
        let (p, _) = closed_loop(
            af,
            FcConfig::default(),
            |_| rc(0.0, 0.0, h, 0.25),
            2.0,
            |_, _| {},
        );
        let target = 0.25 * 200f64.to_radians();
        assert!((p.x.w.z - target).abs() < 0.02 * target, "{}", p.x.w.z);
        // nose right = psi (CCW from above) decreasing
        let psi = dart_framework::msg::frames::heading_fixed(&UnitQuaternion::new_normalize(p.x.q));
        assert!(psi < -0.5, "{psi}");
    }

    #[test]
    fn bad_state_holds_and_idle_stops() {
        let mut fc = FlightController::new(DART2, FcConfig::default(), 0.002).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let plant = Quadrotor::new(DART2, 0.001, 1, false, -1e9);
        let s = plant.body_state();
        let good = fc.update(Some(&rc(0.0, 0.0, 0.3, 0.0)), &s, &mut rng);
        assert!((good.throttle[0] - 0.3).abs() < 1e-9);
        let mut bad = s;
        bad.w_body.y = f64::INFINITY;
        assert_eq!(
            fc.update(Some(&rc(0.5, 0.0, 0.9, 0.0)), &bad, &mut rng),
            good
        );
        assert_eq!(fc.rejected, 1);
        assert_eq!(
            fc.update(Some(&rc(0.5, 0.0, 0.0, 0.0)), &s, &mut rng),
            MotorCommands::default()
        );
    }

    #[test]
    fn a_stale_frame_is_a_lost_signal() {
        let mut fc = FlightController::new(DART2, FcConfig::default(), 0.002).unwrap();
        let ok = rc(0.1, 0.0, 0.5, 0.0);
        assert_eq!(fc.signal_loss(ok, 100, 1000), ok, "no timeout: held");
        fc.rx_timeout_ticks = 300;
        assert_eq!(
            fc.signal_loss(ok, 100, 400),
            ok,
            "300 ticks old: still the signal"
        );
        let lost = fc.signal_loss(ok, 100, 401);
        assert!(lost.failsafe && lost.us == ok.us, "{lost:?}");
        assert_eq!(fc.sticks(Some(&lost)).throttle, fc.cfg.failsafe_throttle);
    }

    #[test]
    fn failsafe_landing_stops_the_motors_after_the_landing_time() {
        let mut fc = FlightController::new(DART2, FcConfig::default(), 0.002).unwrap();
        fc.landing_ticks = 100;
        let m = MotorCommands {
            throttle: [0.27; 4],
        };
        let mut fs = rc(0.0, 0.0, 0.5, 0.0);
        fs.failsafe = true;
        let ok = rc(0.0, 0.0, 0.5, 0.0);
        // a failsafe of 50 ticks clears before the landing time: nothing latched
        for k in 0..70 {
            let r = if (10..60).contains(&k) { &fs } else { &ok };
            assert_eq!(fc.landing(Some(r), m, k), m, "{k}");
        }
        // a failsafe from tick 100 on: the landing throttle until 200, then off for good
        for k in 100..400 {
            let r = if k < 300 { &fs } else { &ok };
            let out = fc.landing(Some(r), m, k);
            if k < 200 {
                assert_eq!(out, m, "{k}");
            } else {
                assert_eq!(
                    out,
                    MotorCommands::default(),
                    "{k}: disarmed, also after the signal returns"
                );
            }
        }
        assert!(fc.disarmed);
        // landing time 0 (the default): the failsafe throttle is held however long
        let mut fc = FlightController::new(DART2, FcConfig::default(), 0.002).unwrap();
        for k in 0..100_000 {
            assert_eq!(fc.landing(Some(&fs), m, k), m);
        }
    }
}
