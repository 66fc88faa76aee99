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
//! Safe behaviour: a command with a non-finite throttle is rejected (counted in
//! `rejected`) and the last good command is held; finite throttles outside [0, 1] are
//! clamped (counted in `clamped`).

use super::airframe::{Airframe, G, PRESETS, SPIN};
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
        x.rotor.map(|o| self.k_f * o * o)
    }

    /// Force (fixed frame, without gravity) and torque (body) acting on the body.
    fn wrench(&self, x: &RigidState, rot: &UnitQuaternion<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let t = self.thrusts(x);
        let total: f64 = t.iter().sum();
        let f_fixed = rot * Vector3::new(0.0, 0.0, -total) - x.v * self.af.drag;
        let mut tau = -x.w * self.af.angular_damping;
        for ((ri, ti), si) in self.r.iter().zip(t).zip(SPIN) {
            tau += ri.cross(&Vector3::new(0.0, 0.0, -ti));
            tau.z += si * self.af.moment_constant * ti;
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

impl Block for Quadrotor {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        // each command sample is applied (or rejected and counted) once; between
        // samples the rotor-speed commands hold
        if let Some(m) = io.fresh(MOTORS) {
            let u = m.throttle;
            self.set_throttle(&u);
        }
        self.advance();
        io.write(STATE, self.body_state());
        io.count_to(REJECTED, self.rejected);
        io.count_to(CLAMPED, self.clamped);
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
}
