//! `quadrotor`: the simulated plant, a 6-DOF rigid body with four lagged rotors in X
//! configuration (the model of SIMULATION.md, as in RotorPy `multirotor.py` and
//! PX4 SIH), integrated with classical RK4 at `physics_hz` (>= 1 kHz).
//!
//! State: position p and velocity v of the centre of thrust in the fixed frame,
//! attitude q = q_fixed_body, body rates ω (FRD), rotor speeds Ω_i.
//!
//! ```text
//! p' = v
//! v' = g + R(q) (0, 0, −Σ T_i) / m − (c_d / m) v        g = (0, −9.81, 0) (fixed frame)
//! q' = ½ q ⊗ (0, ω)
//! ω' = J⁻¹ (τ − ω × J ω),   τ = Σ r_i × (0, 0, −T_i) + Σ s_i c_m T_i e_z − c_ω ω
//! Ω_i' = (Ω_cmd,i − Ω_i) / τ_m
//! T_i = k_f Ω_i²,   k_f = T_max / Ω_max²
//! ```
//!
//! `r_i` are the rotor positions of the X (arm l at ±45°), `s_i` the spin signs
//! (order and signs in [`MotorCommands`] and [`super::airframe::SPIN`]). The ESC maps
//! throttle u ∈ [0, 1] to a rotor speed command: `thrust_curve = "linear"` (default,
//! thrust linear in throttle as in AirSim's `RotorActuator`): Ω_cmd = Ω_max √u;
//! `"quadratic"` (speed linear in throttle): Ω_cmd = Ω_max u.
//!
//! Timing under LET: the release at tick t reads the latest `motors`, integrates
//! from t to t + period in `n = ceil(physics_hz / rate)` RK4 substeps and writes the
//! state at t + period, which is published at t + period (keep the default deadline):
//! a sample published at tick t is the truth at tick t.
//!
//! Ground: the body cannot go below `ground_y`; on contact the position is clamped,
//! velocity and body rates are zeroed while it is pushed down (contact = stop), and
//! the specific force reads the support (−R⁻¹g). `contacts` counts touch-downs.
//!
//! Ports: in `motors` ([`MotorCommands`], optional: unwired or before the first
//! command, the motors hold the hover command, so the body starts hovering);
//! out `state` ([`BodyState`], columns `state.p_fixed.x`, ..., `state.q_fixed_body.w`,
//! `state.w_body.x`, `state.f_body.z`, `state.rotor_speed.0`, `state.on_ground`).
//!
//! Parameters: `preset` (`dart1` | `dart2`, see [`super::airframe`]) and per-field
//! overrides (0, or −1 for the two damping terms, = take the preset's value).
//!
//! Weather and realism ([`Weather`], docs/simulator.md; all off by default, and then
//! nothing is drawn from the generator and the plant is the one above bit for bit):
//! the drag acts on the air-relative velocity, −(c_d/m)(v − w) with the wind w of
//! [`super::wind`]; each thrust is T_i = g_T,i (V/V₀)² η_GE(z) k_f Ω_i² with the rotor
//! gains of [`super::thrust_spread`], the battery factor of [`super::battery`] and the
//! ground effect of [`super::ground_effect`]; each yaw moment g_Q,i c_m T_i.
//!
//! Safe behaviour: a command with a non-finite throttle is rejected (counted in
//! `rejected`) and the last good command is held; finite throttles outside [0, 1] are
//! clamped (counted in `clamped`).

use super::airframe::{Airframe, G, PRESETS, SPIN};
use super::battery::{Battery, MotorTable};
use super::rotor_torque_turbulence::TorqueTurbulence;
use super::thrust_spread::Spread;
use super::wind::{Wind, WindParams};
use super::{ground_effect, thrust_spread};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{BodyState, Health, MotorCommands};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

const MOTORS: In<MotorCommands> = In::new(
    0,
    "motors",
    "Normalised throttle per rotor (unwired: hover command)",
);
const STATE: Out<BodyState> = Out::new(0, "state", "Ground truth at the publication tick");
const REJECTED: Counter = Counter::new(0, "rejected", "motor commands rejected as non-finite");
const CLAMPED: Counter = Counter::new(1, "clamped", "throttles clamped into [0, 1]");
const HEALTH: Out<Health> = Out::health(1, &[REJECTED.spec(), CLAMPED.spec()]);

const fn pos(name: &'static str, max: f64, unit: &'static str, doc: &'static str) -> ParamSpec {
    ParamSpec::new(name, ParamKind::Float { min: 0.0, max }, unit)
        .default("0.0")
        .doc(doc)
}

pub const SPEC: BlockSpec = BlockSpec {
    kind: "quadrotor",
    doc: "Simulated X quadrotor: 6-DOF rigid body, quaternion attitude, rotor lag, T = k_f w^2, \
          yaw moment, linear drag, angular damping, RK4 at physics_hz; fixed frame (y up), body FRD.",
    inputs: &[MOTORS.spec()],
    outputs: &[STATE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("preset", ParamKind::Str { choices: PRESETS }, "1")
            .default("\"dart2\"")
            .doc("airframe: dart1 (DART-1.0, 1 kg, 250 mm) or dart2 (DART-1.1..2.x, 1.37 kg, 350 mm)"),
        pos("mass", 20.0, "kg", "mass (0 = preset)"),
        pos("arm", 2.0, "m", "centre-to-motor distance (0 = preset)"),
        ParamSpec::new("inertia", ParamKind::Vec3 { min: 0.0, max: 10.0 }, "kg m^2")
            .default("(0.0, 0.0, 0.0)")
            .doc("principal inertia (body x, y, z); (0, 0, 0) = preset"),
        pos("max_thrust", 200.0, "N", "thrust of one rotor at full throttle (0 = preset)"),
        pos("max_rotor_speed", 10000.0, "rad/s", "rotor speed at full throttle (0 = preset)"),
        pos("motor_tau", 1.0, "s", "rotor-speed time constant (0 = preset)"),
        pos("moment_constant", 1.0, "m", "yaw torque per newton of thrust (0 = preset)"),
        ParamSpec::new("drag", ParamKind::Float { min: -1.0, max: 100.0 }, "N/(m/s)")
            .default("-1.0")
            .doc("linear translational drag (-1 = preset)"),
        ParamSpec::new("angular_damping", ParamKind::Float { min: -1.0, max: 10.0 }, "N m/(rad/s)")
            .default("-1.0")
            .doc("angular damping (-1 = preset)"),
        ParamSpec::new("thrust_curve", ParamKind::Str { choices: &["linear", "quadratic"] }, "1")
            .default("\"linear\"")
            .doc("ESC map: linear = thrust linear in throttle, quadratic = rotor speed linear in throttle"),
        ParamSpec::new("physics_hz", ParamKind::Int { min: 1000, max: 100_000 }, "Hz")
            .default("1000")
            .doc("internal integration rate; substeps per release = ceil(physics_hz / rate)"),
        ParamSpec::new("p0", ParamKind::Vec3 { min: -1000.0, max: 1000.0 }, "m")
            .default("(0.0, 0.0, 4.0)")
            .doc("initial position, fixed frame (hovering 4 m in front of the marker)"),
        ParamSpec::new("v0", ParamKind::Vec3 { min: -100.0, max: 100.0 }, "m/s")
            .default("(0.0, 0.0, 0.0)")
            .doc("initial velocity, fixed frame"),
        ParamSpec::new("psi0", ParamKind::Float { min: -std::f64::consts::PI, max: std::f64::consts::PI }, "rad")
            .default("0.0")
            .doc("initial heading about +y_fixed (0 faces the marker), level attitude"),
        ParamSpec::new("ground_y", ParamKind::Float { min: -1000.0, max: 1000.0 }, "m")
            .default("-1.5")
            .doc("altitude of the ground plane (the marker centre is at y = 0)"),
        // weather and realism (docs/simulator.md "Weather and realism"): all off by default
        pos("wind_speed", 50.0, "m/s", "steady wind speed (sim/wind.rs)"),
        ParamSpec::new("wind_direction", ParamKind::Float { min: -std::f64::consts::PI, max: std::f64::consts::PI }, "rad")
            .default("0.0")
            .doc("direction the wind blows to, about +y_fixed (0: +z_fixed, away from the marker)"),
        ParamSpec::new("wind_direction_spread", ParamKind::Float { min: 0.0, max: std::f64::consts::PI }, "rad")
            .default("0.0")
            .doc("the flight's direction is drawn uniformly within +-spread of wind_direction (pi: any)"),
        pos("turbulence_w20", 50.0, "m/s", "Dryden low-altitude turbulence: wind 20 ft up that sets the intensities (MIL-F-8785C; 0 = none)"),
        pos("turbulence_height", 1000.0, "m", "height for the Dryden scale lengths (0 = p0 above ground_y; clamped to 10..1000 ft)"),
        ParamSpec::new("turbulence_speed", ParamKind::Float { min: 0.01, max: 100.0 }, "m/s")
            .default("1.0")
            .doc("lowest speed at which the frozen turbulence is carried past the drone"),
        pos("turbulence_horizontal", 10.0, "1", "Dryden horizontal intensity sigma_u = sigma_v as a multiple of sigma_w (0 = the low-altitude form's ratio; 1 = isotropic)"),
        pos("gust_amplitude", 50.0, "m/s", "1-cosine discrete gust amplitude V_m (MIL-F-8785C; 0 = none)"),
        ParamSpec::new("gust_length", ParamKind::Float { min: 0.01, max: 1000.0 }, "m")
            .default("5.0")
            .doc("gust length d_m (rise over d_m, fall over the next d_m)"),
        pos("gust_rate", 10.0, "1/s", "mean gusts per second (Poisson; random horizontal direction each)"),
        pos("battery_capacity", 100.0, "Ah", "LiPo capacity; 0 = no battery model (thrust independent of the voltage)"),
        ParamSpec::new("battery_resistance", ParamKind::Float { min: 0.0, max: 10.0 }, "ohm")
            .default("0.08")
            .doc("internal resistance of the pack"),
        ParamSpec::new("battery_soc", ParamKind::Float { min: 0.0, max: 1.0 }, "1")
            .default("1.0")
            .doc("state of charge at the start (highest of the draw)"),
        ParamSpec::new("battery_soc_spread", ParamKind::Float { min: 0.0, max: 1.0 }, "1")
            .default("0.0")
            .doc("the start state is drawn uniformly in [battery_soc - spread, battery_soc]"),
        pos("thrust_spread", 0.5, "1", "std of the per-rotor thrust gain, drawn per flight"),
        pos("moment_spread", 0.5, "1", "std of the per-rotor yaw-moment gain, drawn per flight"),
        pos("torque_turbulence", 0.5, "1", "std of each rotor's relative drag-torque fluctuation from rotor-scale inflow turbulence (sim/rotor_torque_turbulence.rs; 0 = none)"),
        ParamSpec::new("torque_turbulence_scale", ParamKind::Float { min: 0.01, max: 100.0 }, "m")
            .default("1.0")
            .doc("eddy scale L of the torque turbulence, carried past at turbulence_speed"),
        ParamSpec::new("ground_effect", ParamKind::Bool, "1")
            .default("false")
            .doc("Cheeseman-Bennett ground effect, bounded at z = R/2"),
        pos("rotor_radius", 1.0, "m", "rotor radius for the ground effect (0 = preset: 5 or 7 inch props)"),
    ],
    rates: RateSpec::Range { min: 50, max: 10_000 },
    default_rate: 1000,
    build,
    portable: true,
};

/// The integrated state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidState {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    /// q_fixed_body (kept unit by renormalising after each substep).
    pub q: Quaternion<f64>,
    pub w: Vector3<f64>,
    pub rotor: [f64; 4],
}

impl RigidState {
    fn axpy(&self, d: &RigidState, h: f64) -> RigidState {
        let mut rotor = self.rotor;
        for (r, dr) in rotor.iter_mut().zip(d.rotor) {
            *r += h * dr;
        }
        RigidState {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
            rotor,
        }
    }
}

/// The plant.
pub struct Quadrotor {
    pub af: Airframe,
    pub x: RigidState,
    /// Rotor speed commands, rad/s.
    pub omega_cmd: [f64; 4],
    quadratic: bool,
    substeps: u32,
    dt: f64,
    ground_y: f64,
    j_inv: Vector3<f64>,
    k_f: f64,
    r: [Vector3<f64>; 4],
    on_ground: bool,
    /// Wind, battery, rotor spread, ground effect (None: the ideal plant, bit for bit).
    pub weather: Option<Weather>,
    /// Touch-downs on the ground plane.
    pub contacts: u64,
    /// Commands rejected as non-finite.
    pub rejected: u64,
    /// Throttles clamped into [0, 1].
    pub clamped: u64,
}

fn override_or(v: f64, preset: f64) -> f64 {
    if v > 0.0 { v } else { preset }
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let preset = p.string("preset")?;
    let mut af =
        Airframe::preset(&preset).ok_or_else(|| ParamError::new("preset", "unknown preset"))?;
    af.mass = override_or(p.f64("mass")?, af.mass);
    af.arm = override_or(p.f64("arm")?, af.arm);
    let i = p.vec3("inertia")?;
    if i != Vector3::zeros() {
        if i.iter().any(|c| *c <= 0.0) {
            return Err(ParamError::new(
                "inertia",
                "all three moments must be > 0 (or all 0 for the preset)",
            ));
        }
        if i.x + i.y < i.z || i.y + i.z < i.x || i.z + i.x < i.y {
            return Err(ParamError::new(
                "inertia",
                "violates the triangle inequality of a rigid body",
            ));
        }
        af.inertia = i;
    }
    af.max_thrust = override_or(p.f64("max_thrust")?, af.max_thrust);
    af.max_rotor_speed = override_or(p.f64("max_rotor_speed")?, af.max_rotor_speed);
    af.motor_tau = override_or(p.f64("motor_tau")?, af.motor_tau);
    af.moment_constant = override_or(p.f64("moment_constant")?, af.moment_constant);
    let drag = p.f64("drag")?;
    let ang = p.f64("angular_damping")?;
    for (name, v) in [("drag", drag), ("angular_damping", ang)] {
        if v < 0.0 && v != -1.0 {
            return Err(ParamError::new(name, "must be >= 0, or -1 for the preset"));
        }
    }
    if drag >= 0.0 {
        af.drag = drag;
    }
    if ang >= 0.0 {
        af.angular_damping = ang;
    }
    if 4.0 * af.max_thrust <= af.mass * G {
        return Err(ParamError::new(
            "max_thrust",
            "four rotors cannot lift the mass",
        ));
    }
    let physics_hz = p.u32("physics_hz")?;
    let substeps = physics_hz.div_ceil(ctx.rate_hz).max(1);
    let mut q = Quadrotor::new(
        af,
        ctx.period_s(),
        substeps,
        p.string("thrust_curve")? == "quadratic",
        p.f64("ground_y")?,
    );
    let p0 = p.vec3("p0")?;
    if p0.y < q.ground_y {
        return Err(ParamError::new("p0", "starts below ground_y"));
    }
    q.x.p = p0;
    q.weather = Weather::from_params(p, &preset, p0.y - q.ground_y, ctx.period_s())?;
    q.x.v = p.vec3("v0")?;
    q.x.q = dart_framework::msg::frames::q_fixed_body_level(p.f64("psi0")?).into_inner();
    Ok(Box::new(q))
}

impl Quadrotor {
    /// A plant hovering at the origin, level, heading 0, motors at hover speed.
    pub fn new(af: Airframe, period_s: f64, substeps: u32, quadratic: bool, ground_y: f64) -> Self {
        let mut s = Self {
            af,
            x: RigidState {
                p: Vector3::zeros(),
                v: Vector3::zeros(),
                q: dart_framework::msg::frames::q_fixed_body_level(0.0).into_inner(),
                w: Vector3::zeros(),
                rotor: [0.0; 4],
            },
            omega_cmd: [0.0; 4],
            quadratic,
            substeps: substeps.max(1),
            dt: period_s / f64::from(substeps.max(1)),
            ground_y,
            j_inv: af.inertia.map(|v| 1.0 / v),
            k_f: af.k_f(),
            r: af.rotor_positions(),
            on_ground: false,
            weather: None,
            contacts: 0,
            rejected: 0,
            clamped: 0,
        };
        let hover = [af.hover_throttle(); 4];
        s.set_throttle(&hover);
        s.x.rotor = s.omega_cmd;
        s
    }

    /// Integration substep, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Sets the rotor-speed commands from ESC throttles (see the module doc).
    pub fn set_throttle(&mut self, u: &[f64; 4]) {
        if u.iter().any(|v| !v.is_finite()) {
            self.rejected += 1;
            return;
        }
        for (cmd, &ui) in self.omega_cmd.iter_mut().zip(u) {
            let c = ui.clamp(0.0, 1.0);
            if c != ui {
                self.clamped += 1;
            }
            let f = if self.quadratic { c } else { c.sqrt() };
            *cmd = self.af.max_rotor_speed * f;
        }
    }

    fn thrusts(&self, x: &RigidState) -> [f64; 4] {
        let t = x.rotor.map(|o| self.k_f * o * o);
        match &self.weather {
            None => t,
            Some(w) => w.thrusts(t, x.p.y - self.ground_y),
        }
    }

    /// Force (fixed frame, without gravity) and torque (body) acting on the body.
    fn wrench(&self, x: &RigidState, rot: &UnitQuaternion<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let t = self.thrusts(x);
        let total: f64 = t.iter().sum();
        // drag acts on the air-relative velocity (sim/wind.rs)
        let v_air = match &self.weather {
            None => x.v,
            Some(w) => x.v - w.wind_now(),
        };
        let f_fixed = rot * Vector3::new(0.0, 0.0, -total) - v_air * self.af.drag;
        let mut tau = -x.w * self.af.angular_damping;
        let moment = self
            .weather
            .as_ref()
            .map_or(Spread::NONE.moment, |w| match &w.torque {
                None => w.spread.moment,
                Some(q) => std::array::from_fn(|i| w.spread.moment[i] * (1.0 + q.now[i])),
            });
        for (((ri, ti), si), gi) in self.r.iter().zip(t).zip(SPIN).zip(moment) {
            tau += ri.cross(&Vector3::new(0.0, 0.0, -ti));
            tau.z += si * self.af.moment_constant * ti * gi;
        }
        (f_fixed, tau)
    }

    /// The state derivative of the module doc.
    pub fn derivative(&self, x: &RigidState) -> RigidState {
        let rot = UnitQuaternion::new_normalize(x.q);
        let (f, tau) = self.wrench(x, &rot);
        let jw = x.w.component_mul(&self.af.inertia);
        let w_dot = (tau - x.w.cross(&jw)).component_mul(&self.j_inv);
        let mut rotor = [0.0; 4];
        for ((d, o), c) in rotor.iter_mut().zip(x.rotor).zip(self.omega_cmd) {
            *d = (c - o) / self.af.motor_tau;
        }
        RigidState {
            p: x.v,
            v: Vector3::new(0.0, -G, 0.0) + f / self.af.mass,
            q: x.q * Quaternion::from_imag(x.w) * 0.5,
            w: w_dot,
            rotor,
        }
    }

    /// One classical RK4 step of length `h` (no ground, no renormalisation).
    pub fn rk4(&self, x: &RigidState, h: f64) -> RigidState {
        let k1 = self.derivative(x);
        let k2 = self.derivative(&x.axpy(&k1, h / 2.0));
        let k3 = self.derivative(&x.axpy(&k2, h / 2.0));
        let k4 = self.derivative(&x.axpy(&k3, h));
        let mut out = x.axpy(&k1, h / 6.0);
        out = out.axpy(&k2, h / 3.0);
        out = out.axpy(&k3, h / 3.0);
        out.axpy(&k4, h / 6.0)
    }

    /// Integrates one release period: substeps, renormalisation, ground contact.
    pub fn advance(&mut self) {
        for _ in 0..self.substeps {
            let mut x = self.rk4(&self.x, self.dt);
            let n = x.q.norm();
            if n > 0.0 && n.is_finite() {
                x.q /= n;
            }
            let mut contact = false;
            if x.p.y <= self.ground_y && x.v.y <= 0.0 {
                x.p.y = self.ground_y;
                x.v = Vector3::zeros();
                x.w = Vector3::zeros();
                contact = true;
            }
            if contact && !self.on_ground {
                self.contacts += 1;
            }
            self.on_ground = contact;
            self.x = x;
        }
    }

    /// The truth message of the current state.
    pub fn body_state(&self) -> BodyState {
        let rot = UnitQuaternion::new_normalize(self.x.q);
        let f_body = if self.on_ground {
            rot.inverse() * Vector3::new(0.0, G, 0.0)
        } else {
            let (f, _) = self.wrench(&self.x, &rot);
            rot.inverse() * (f / self.af.mass)
        };
        BodyState {
            p_fixed: self.x.p,
            v_fixed: self.x.v,
            q_fixed_body: rot,
            w_body: self.x.w,
            f_body,
            rotor_speed: self.x.rotor,
            on_ground: self.on_ground,
        }
    }
}

impl Quadrotor {
    /// The weather of this release (wind sample, battery), drawn from `rng`; the
    /// per-flight draws at the first release. Nothing is drawn without weather.
    pub fn update_weather(&mut self, rng: &mut impl rand::Rng) {
        let raw = self.x.rotor.map(|o| self.k_f * o * o);
        if let Some(w) = self.weather.as_mut() {
            w.release(&raw, rng);
        }
    }
}

impl Block for Quadrotor {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        // each command sample is applied (or rejected and counted) once; between
        // samples the rotor-speed commands hold
        if let Some(m) = io.fresh(MOTORS) {
            let u = m.throttle;
            self.set_throttle(&u);
        }
        self.update_weather(ctx.rng);
        self.advance();
        io.write(STATE, self.body_state());
        io.count_to(REJECTED, self.rejected);
        io.count_to(CLAMPED, self.clamped);
    }
}

/// The plant's disturbances (docs/simulator.md "Weather and realism"): wind through
/// the drag of the air-relative velocity, battery sag (thrust ∝ V²), rotor-to-rotor
/// spread and ground effect. Per-flight draws come from the plant's generator at the
/// first release, in this order: rotor gains (8 normal draws, when a spread is set),
/// battery start state (1 uniform, when battery_soc_spread > 0), then the wind's
/// direction and turbulence state, then the wind's per-release draws, then the four draws
/// of the rotor torque turbulence (sim/rotor_torque_turbulence.rs, when on).
#[derive(Clone, Debug, PartialEq)]
pub struct Weather {
    pub wind: Option<Wind>,
    pub battery: Option<Battery>,
    soc_spread: f64,
    spread_sigma: (f64, f64),
    pub spread: Spread,
    /// Rotor-scale inflow turbulence on the drag torques (None: off).
    pub torque: Option<TorqueTurbulence>,
    /// Rotor radius of the ground effect, m (None: no ground effect).
    pub ground_radius: Option<f64>,
    /// Thrust factor of the battery for this release.
    pub battery_gain: f64,
    drawn: bool,
    period: f64,
    /// Releases so far: the next release is at `releases * period` s (a count, so
    /// the time is not a float sum that drifts with the number of steps).
    releases: u64,
}

impl Weather {
    fn from_params(
        p: &Params,
        preset: &str,
        height0: f64,
        period: f64,
    ) -> Result<Option<Self>, ParamError> {
        let wind = WindParams {
            speed: p.f64("wind_speed")?,
            direction: p.f64("wind_direction")?,
            direction_spread: p.f64("wind_direction_spread")?,
            turbulence_w20: p.f64("turbulence_w20")?,
            turbulence_height: match p.f64("turbulence_height")? {
                h if h > 0.0 => h,
                _ => height0,
            },
            turbulence_speed: p.f64("turbulence_speed")?,
            turbulence_horizontal: p.f64("turbulence_horizontal")?,
            gust_amplitude: p.f64("gust_amplitude")?,
            gust_length: p.f64("gust_length")?,
            gust_rate: p.f64("gust_rate")?,
        };
        let capacity = p.f64("battery_capacity")?;
        let battery = if capacity > 0.0 {
            let motor = MotorTable::preset(preset)
                .ok_or_else(|| ParamError::new("preset", "unknown preset"))?;
            Some(Battery::new(
                motor,
                capacity,
                p.f64("battery_resistance")?,
                p.f64("battery_soc")?,
            ))
        } else {
            None
        };
        let spread_sigma = (p.f64("thrust_spread")?, p.f64("moment_spread")?);
        let sq = p.f64("torque_turbulence")?;
        let ground_radius = if p.bool("ground_effect")? {
            Some(match p.f64("rotor_radius")? {
                r if r > 0.0 => r,
                _ => ground_effect::preset_radius(preset),
            })
        } else {
            None
        };
        Self::new(
            wind,
            battery,
            p.f64("battery_soc_spread")?,
            spread_sigma,
            ground_radius,
            period,
        )
        .or_else(|| (sq > 0.0).then(|| Self::off(period)))
        .map(|mut w| {
            if sq > 0.0 {
                w.torque = Some(TorqueTurbulence::new(
                    sq,
                    p.f64("torque_turbulence_scale")?,
                    p.f64("turbulence_speed")?,
                    period,
                ));
            }
            Ok(w)
        })
        .transpose()
    }

    /// The disturbances of a plant released every `period` seconds; None when all are
    /// off (the ideal plant).
    pub fn new(
        wind: WindParams,
        battery: Option<Battery>,
        soc_spread: f64,
        spread_sigma: (f64, f64),
        ground_radius: Option<f64>,
        period: f64,
    ) -> Option<Self> {
        let any = wind.any()
            || battery.is_some()
            || spread_sigma.0 > 0.0
            || spread_sigma.1 > 0.0
            || ground_radius.is_some();
        any.then(|| Self {
            wind: wind.any().then(|| Wind::new(wind, period)),
            battery,
            soc_spread,
            spread_sigma,
            ground_radius,
            ..Self::off(period)
        })
    }

    /// Every disturbance off (the base of [`Self::new`]).
    fn off(period: f64) -> Self {
        Self {
            wind: None,
            battery: None,
            soc_spread: 0.0,
            spread_sigma: (0.0, 0.0),
            spread: Spread::NONE,
            torque: None,
            ground_radius: None,
            battery_gain: 1.0,
            drawn: false,
            period,
            releases: 0,
        }
    }

    /// The wind of this release, fixed frame.
    pub fn wind_now(&self) -> Vector3<f64> {
        self.wind.as_ref().map_or_else(Vector3::zeros, |w| w.now)
    }

    /// Thrusts with the rotor gains, the battery factor and the ground effect at
    /// `height` (m above the ground plane).
    pub fn thrusts(&self, t: [f64; 4], height: f64) -> [f64; 4] {
        let ge = self
            .ground_radius
            .map_or(1.0, |r| ground_effect::thrust_ratio(r, height));
        let k = self.battery_gain * ge;
        let mut out = t;
        for (o, g) in out.iter_mut().zip(self.spread.thrust) {
            *o *= g * k;
        }
        out
    }

    /// Per release: the first time the per-flight draws, then the wind sample and the
    /// battery's discharge by the thrusts `raw` (before the battery factor).
    pub fn release(&mut self, raw: &[f64; 4], rng: &mut impl rand::Rng) {
        if !self.drawn {
            let (st, sq) = self.spread_sigma;
            if st > 0.0 || sq > 0.0 {
                self.spread = thrust_spread::Spread::draw(st, sq, rng);
            }
            if let Some(b) = self.battery.as_mut()
                && self.soc_spread > 0.0
            {
                let u: f64 = rng.random();
                b.soc = (b.soc - self.soc_spread * u).max(0.0);
            }
            self.drawn = true;
        }
        if let Some(w) = self.wind.as_mut() {
            w.sample(self.releases as f64 * self.period, rng);
        }
        if let Some(q) = self.torque.as_mut() {
            q.sample(rng);
        }
        if let Some(b) = self.battery.as_mut() {
            let with_spread: [f64; 4] =
                std::array::from_fn(|i| raw[i] * self.spread.thrust[i] * self.battery_gain);
            self.battery_gain = b.step(&with_spread, self.period);
        }
        self.releases += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::super::airframe::{DART1, DART2};
    use super::*;

    fn plant(af: Airframe, rate: u32, physics: u32) -> Quadrotor {
        Quadrotor::new(
            af,
            1.0 / f64::from(rate),
            physics.div_ceil(rate),
            false,
            -1e9,
        )
    }

    #[test]
    fn hover_throttle_holds_position() {
        for af in [DART1, DART2] {
            let mut q = plant(af, 1000, 1000);
            let p0 = q.x.p;
            for _ in 0..5000 {
                q.advance();
            }
            let s = q.body_state();
            assert!((s.p_fixed - p0).norm() < 1e-3, "{:?}", s.p_fixed);
            // the accelerometer of a hovering level body reads (0, 0, -g) in FRD
            assert!(
                (s.f_body - Vector3::new(0.0, 0.0, -G)).norm() < 1e-9,
                "{:?}",
                s.f_body
            );
            assert!(s.w_body.norm() < 1e-9);
        }
    }

    #[test]
    fn free_fall_accelerates_at_g() {
        let mut q = plant(DART2, 1000, 1000);
        q.af.drag = 0.0;
        q.x.rotor = [0.0; 4];
        q.set_throttle(&[0.0; 4]);
        for _ in 0..1000 {
            q.advance();
        }
        // y(1 s) = -g/2, v = -g; specific force 0 (an accelerometer in free fall)
        assert!((q.x.v.y + G).abs() < 1e-9, "{}", q.x.v.y);
        assert!((q.x.p.y + G / 2.0).abs() < 1e-9, "{}", q.x.p.y);
        assert!(q.body_state().f_body.norm() < 1e-12);
    }

    #[test]
    fn rotor_lag_time_constant() {
        let mut q = plant(DART1, 1000, 1000);
        q.x.rotor = [0.0; 4];
        q.set_throttle(&[1.0; 4]);
        let tau = DART1.motor_tau;
        let n = (tau * 1000.0).round() as usize; // 25 steps = tau
        for _ in 0..n {
            q.advance();
        }
        let frac = q.x.rotor[0] / DART1.max_rotor_speed;
        assert!((frac - (1.0 - libm::exp(-1.0f64))).abs() < 1e-7, "{frac}");
    }

    #[test]
    fn quadratic_curve_maps_speed_linearly() {
        let mut q = Quadrotor::new(DART2, 0.001, 1, true, 0.0);
        q.set_throttle(&[0.5; 4]);
        assert!((q.omega_cmd[0] - 0.5 * DART2.max_rotor_speed).abs() < 1e-9);
        let mut l = Quadrotor::new(DART2, 0.001, 1, false, 0.0);
        l.set_throttle(&[0.25; 4]);
        // linear thrust: a quarter throttle gives a quarter thrust
        let t = l.af.k_f() * l.omega_cmd[0] * l.omega_cmd[0];
        assert!((t - 0.25 * DART2.max_thrust).abs() < 1e-9);
    }

    #[test]
    fn torque_free_spin_conserves_momentum_and_energy() {
        let mut af = DART2;
        af.inertia = Vector3::new(0.02, 0.03, 0.045);
        af.angular_damping = 0.0;
        let mut q = plant(af, 1000, 1000);
        q.x.rotor = [0.0; 4];
        q.set_throttle(&[0.0; 4]);
        q.x.w = Vector3::new(1.0, 2.0, 3.0); // tumbling about no principal axis
        let l =
            |q: &Quadrotor| UnitQuaternion::new_normalize(q.x.q) * q.x.w.component_mul(&af.inertia);
        let e = |q: &Quadrotor| 0.5 * q.x.w.dot(&q.x.w.component_mul(&af.inertia));
        let (l0, e0) = (l(&q), e(&q));
        for _ in 0..3000 {
            q.advance();
        }
        assert!(
            (l(&q) - l0).norm() < 1e-7 * l0.norm(),
            "{:?} {:?}",
            l(&q),
            l0
        );
        assert!((e(&q) - e0).abs() < 1e-7 * e0);
        // and the body rates did change (the test is not trivial)
        assert!((q.x.w - Vector3::new(1.0, 2.0, 3.0)).norm() > 0.1);
    }

    #[test]
    fn rk4_is_fourth_order() {
        // Analytic case: falling with linear drag while the rotors spin up from rest.
        // v(t) = v∞ + (v0 − v∞) e^{−ct/m}, Ω(t) = Ω_c (1 − e^{−t/τ}); here thrust is
        // cancelled by making the rotors spin but the thrust coefficient tiny.
        let mut af = DART2;
        af.max_thrust = 1e-30; // no thrust: the rotor states are pure lags
        let m = af.mass;
        let c = af.drag;
        let run = |steps: u32| {
            let mut q = Quadrotor::new(af, 1.0, steps, true, -1e9);
            q.x = RigidState {
                p: Vector3::zeros(),
                v: Vector3::new(2.0, 3.0, 0.0),
                q: q.x.q,
                w: Vector3::zeros(),
                rotor: [0.0; 4],
            };
            q.omega_cmd = [100.0; 4];
            q.advance();
            q.x
        };
        let t = 1.0;
        let vinf = Vector3::new(0.0, -G * m / c, 0.0);
        let v0 = Vector3::new(2.0, 3.0, 0.0);
        let k = c / m;
        let v = vinf + (v0 - vinf) * libm::exp(-k * t);
        let p = vinf * t + (v0 - vinf) * (1.0 - libm::exp(-k * t)) / k;
        let om = 100.0 * (1.0 - libm::exp(-t / af.motor_tau));
        let err =
            |x: RigidState| (x.p - p).norm() + (x.v - v).norm() + (x.rotor[0] - om).abs() / 100.0;
        let e1 = err(run(40));
        let e2 = err(run(80));
        let ratio = e1 / e2;
        assert!(
            ratio > 14.0 && ratio < 18.0,
            "e1 {e1:e} e2 {e2:e} ratio {ratio}"
        );
    }

    #[test]
    fn substeps_follow_physics_hz() {
        let q = plant(DART2, 200, 1000);
        assert_eq!(q.substeps, 5);
        assert!((q.dt() - 0.001).abs() < 1e-15);
        let q = plant(DART2, 300, 1000);
        assert_eq!(q.substeps, 4); // ceil: dt = 0.83 ms <= 1 ms
    }

    #[test]
    fn ground_stops_the_body() {
        let mut q = Quadrotor::new(DART2, 0.001, 1, false, -0.5);
        q.set_throttle(&[0.0; 4]);
        for _ in 0..2000 {
            q.advance();
        }
        let s = q.body_state();
        assert_eq!(s.p_fixed.y, -0.5);
        assert_eq!(s.v_fixed, Vector3::zeros());
        assert!(s.on_ground);
        assert_eq!(q.contacts, 1);
        assert!((s.f_body - Vector3::new(0.0, 0.0, -G)).norm() < 1e-9);
        // full throttle takes off again
        q.set_throttle(&[1.0; 4]);
        for _ in 0..200 {
            q.advance();
        }
        assert!(q.x.p.y > -0.5 && !q.body_state().on_ground);
    }

    #[test]
    fn non_finite_commands_hold_the_last_good_one() {
        let mut q = plant(DART2, 1000, 1000);
        q.set_throttle(&[0.5; 4]);
        let good = q.omega_cmd;
        q.set_throttle(&[f64::NAN, 0.1, 0.1, 0.1]);
        assert_eq!(q.omega_cmd, good);
        assert_eq!(q.rejected, 1);
        q.set_throttle(&[2.0, -1.0, 0.5, 0.5]);
        assert_eq!(q.clamped, 2);
        assert_eq!(q.omega_cmd[0], DART2.max_rotor_speed);
        assert_eq!(q.omega_cmd[1], 0.0);
    }

    #[test]
    fn differential_thrust_torques_have_the_frd_signs() {
        let q = plant(DART2, 1000, 1000);
        let mut x = q.x;
        // right rotors (0 front-right, 3 rear-right) faster: right side up, negative roll
        x.rotor[0] *= 1.1;
        x.rotor[3] *= 1.1;
        let d = q.derivative(&x);
        assert!(d.w.x < 0.0 && d.w.y.abs() < 1e-9 && d.w.z.abs() < 1e-6 * d.w.x.abs() + 1e-9);
        // front rotors (0, 2) faster: nose up, positive pitch
        let mut x = q.x;
        x.rotor[0] *= 1.1;
        x.rotor[2] *= 1.1;
        let d = q.derivative(&x);
        assert!(d.w.y > 0.0 && d.w.x.abs() < 1e-9);
        // CCW rotors (0, 1) faster: reaction torque nose right, positive yaw rate
        let mut x = q.x;
        x.rotor[0] *= 1.1;
        x.rotor[1] *= 1.1;
        let d = q.derivative(&x);
        assert!(d.w.z > 0.0 && d.w.x.abs() < 1e-9 && d.w.y.abs() < 1e-9);
    }

    /// Steps the plant with its weather as the block does (minus the ports).
    fn run(q: &mut Quadrotor, n: usize, rng: &mut rand_chacha::ChaCha8Rng) {
        for _ in 0..n {
            q.update_weather(rng);
            q.advance();
        }
    }

    #[test]
    fn steady_wind_carries_the_body_along_through_the_drag() {
        use rand::SeedableRng;
        // hover thrust, level, a 2 m/s wind towards +x: the drag of the air-relative
        // velocity, -c_d (v - w), accelerates the body to the wind's speed with the time
        // constant m / c_d = 1 s: v(t) = W (1 - e^{-t})
        let mut q = plant(DART2, 1000, 1000);
        let wind = WindParams {
            speed: 2.0,
            direction: std::f64::consts::FRAC_PI_2,
            ..Default::default()
        };
        q.weather = Weather::new(wind, None, 0.0, (0.0, 0.0), None, 0.001);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        run(&mut q, 1000, &mut rng);
        let want = 2.0 * (1.0 - libm::exp(-1.0));
        assert!((q.x.v.x - want).abs() < 1e-6, "{} vs {want}", q.x.v.x);
        assert!(q.x.v.z.abs() < 1e-12 && q.x.v.y.abs() < 1e-6);
        run(&mut q, 9000, &mut rng);
        assert!((q.x.v.x - 2.0).abs() < 2.0 * libm::exp(-10.0) + 1e-6);
    }

    #[test]
    fn ground_effect_lifts_a_hover_near_the_floor() {
        use rand::SeedableRng;
        // one rotor radius above the floor: thrust x 16/15, so the hover command
        // accelerates upwards at g (16/15 - 1) = g/15 at first
        let mut q = plant(DART2, 1000, 1000);
        q.ground_y = -0.0889;
        q.af.drag = 0.0;
        q.weather = Weather::new(
            WindParams::default(),
            None,
            0.0,
            (0.0, 0.0),
            Some(0.0889),
            0.001,
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let d = q.derivative(&q.x);
        assert!((d.v.y - G / 15.0).abs() < 1e-9, "{}", d.v.y);
        // far from it: none
        q.x.p.y = 10.0;
        assert!(q.derivative(&q.x).v.y.abs() < 1e-3);
        run(&mut q, 10, &mut rng);
    }

    #[test]
    fn battery_sag_lowers_the_thrust_with_the_square_of_the_voltage() {
        use rand::SeedableRng;
        let mut q = plant(DART2, 1000, 1000);
        let b = Battery::new(super::super::battery::DART2_MOTOR, 2.2, 0.08, 0.5);
        q.weather = Weather::new(WindParams::default(), Some(b), 0.0, (0.0, 0.0), None, 0.001);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        q.update_weather(&mut rng);
        let w = q.weather.as_ref().unwrap();
        let bat = w.battery.unwrap();
        let _ = &mut rng;
        // half charged 4S at the hover current: 4 x 3.84 V - I R = V0, factor 1
        let t_hover = q.k_f * q.x.rotor[0] * q.x.rotor[0];
        let i = 4.0 * super::super::battery::DART2_MOTOR.current_at(t_hover);
        let v = 4.0 * 3.84 - i * 0.08;
        assert!((bat.voltage - v).abs() < 1e-9, "{}", bat.voltage);
        assert_eq!(w.battery_gain, 1.0);
        // the thrust scales with (V / V0)^2: a hover with a pack 2 V lower
        let mut q2 = plant(DART2, 1000, 1000);
        let mut low = bat;
        low.voltage = v - 2.0;
        let gain = ((v - 2.0) / v) * ((v - 2.0) / v);
        assert!((low.gain() - gain).abs() < 1e-12);
        q2.weather = Weather::new(
            WindParams::default(),
            Some(low),
            0.0,
            (0.0, 0.0),
            None,
            0.001,
        );
        q2.weather.as_mut().unwrap().battery_gain = low.gain();
        let d = q2.derivative(&q2.x);
        assert!((d.v.y - G * (gain - 1.0)).abs() < 1e-9, "{}", d.v.y);
    }

    #[test]
    fn torque_turbulence_is_a_yaw_moment_of_two_sigma_c_m_t() {
        use rand::SeedableRng;
        let mut q = plant(DART2, 1000, 1000);
        let mut w = Weather::off(0.001);
        w.torque = Some(TorqueTurbulence::new(0.078, 0.18, 1.0, 0.001));
        q.weather = Some(w);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t0 = q.k_f * q.x.rotor[0] * q.x.rotor[0];
        let (n, mut s2) = (200_000, 0.0);
        for _ in 0..n {
            q.update_weather(&mut rng);
            let tau = q.derivative(&q.x).w.component_mul(&q.af.inertia);
            let m = q.weather.as_ref().unwrap().torque.unwrap().now;
            // the reaction torques of the four rotors with their own fluctuation
            let want: f64 = SPIN
                .iter()
                .zip(m)
                .map(|(si, ni)| si * q.af.moment_constant * t0 * (1.0 + ni))
                .sum();
            assert!((tau.z - want).abs() < 1e-12, "{} vs {want}", tau.z);
            assert!(tau.x.abs() < 1e-12 && tau.y.abs() < 1e-12, "{tau}");
            s2 += tau.z * tau.z;
        }
        // four independent rotors, two of each spin: RMS 2 σ c_m T̄ (200 s of a 0.18 s
        // process: about 2 % standard error)
        let rms = (s2 / f64::from(n)).sqrt();
        let expect = 2.0 * 0.078 * q.af.moment_constant * t0;
        assert!((rms / expect - 1.0).abs() < 0.08, "{rms} vs {expect}");
    }

    #[test]
    fn rotor_spread_makes_a_torque_imbalance_drawn_per_seed() {
        use rand::SeedableRng;
        let spread = |seed| {
            let mut q = plant(DART2, 1000, 1000);
            q.weather = Weather::new(WindParams::default(), None, 0.0, (0.03, 0.05), None, 0.001);
            q.update_weather(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
            let w = q.weather.clone().unwrap();
            (w.spread, q.derivative(&q.x).w)
        };
        let (s1, w1) = spread(1);
        assert_eq!(spread(1).0, s1);
        assert_ne!(spread(2).0, s1);
        // the torque follows from the drawn gains: roll = sum r_y (-T_i g_i) ...
        let q = plant(DART2, 1000, 1000);
        let t0 = q.k_f * q.x.rotor[0] * q.x.rotor[0];
        let mut tau = Vector3::zeros();
        for (((ri, si), gt), gq) in q.r.iter().zip(SPIN).zip(s1.thrust).zip(s1.moment) {
            let ti = t0 * gt;
            tau += ri.cross(&Vector3::new(0.0, 0.0, -ti));
            tau.z += si * q.af.moment_constant * ti * gq;
        }
        let want = tau.component_mul(&q.j_inv);
        assert!((w1 - want).norm() < 1e-9, "{w1} vs {want}");
        assert!(w1.norm() > 0.0);
    }

    #[test]
    fn no_weather_is_the_ideal_plant_bit_for_bit() {
        use rand::SeedableRng;
        // weather parameters all off: no Weather, no draw from the generator
        let mut a = plant(DART2, 1000, 1000);
        a.weather = Weather::new(WindParams::default(), None, 0.0, (0.0, 0.0), None, 0.001);
        assert!(a.weather.is_none());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let before = rng.clone();
        a.set_throttle(&[0.3, 0.29, 0.31, 0.28]);
        run(&mut a, 500, &mut rng);
        assert_eq!(rng, before);
        let mut b = plant(DART2, 1000, 1000);
        b.set_throttle(&[0.3, 0.29, 0.31, 0.28]);
        for _ in 0..500 {
            b.advance();
        }
        assert_eq!(a.x, b.x);
    }
}
