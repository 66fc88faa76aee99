//! `control_routine`: the position/heading controller of the cyber-pilot, the top
//! level (level 1) of the control thread of Fig. 5.3 (the thesis's `controlRoutine()`
//! class, 4.3, 4.4.2, 5.4). It turns the pose error into the attitude command of an
//! angle-mode flight controller: four decoupled PIDs C_x, C_y, C_z, C_ψ (Fig. 4.2),
//! held by [`Pid3d`] (level 2), each a [`crate::pid::Pid`] (level 3). Default 22 Hz,
//! half the 44 Hz PPM frame rate (4.4.2).
//!
//! # Equations
//!
//! Error in the fixed frame (x horizontal, y altitude up, z distance from the marker):
//! e^f = Q̄ − Q (set-point minus estimated position), heading error
//! e_ψ = wrap(ψ_d^f − ψ_b^f) ∈ (−π, π] (`frames::wrap_pi`).
//!
//! Heading mixing (5.1): e^b = R_y(ψ_b^f)⁻¹ e^f, where R_y(ψ) is the rotation by ψ
//! about +y_fixed (`frames::rot_heading`) and the inverse is its transpose:
//!
//! ```text
//! e^b_x = e^f_x cos ψ − e^f_z sin ψ
//! e^b_y = e^f_y
//! e^b_z = e^f_x sin ψ + e^f_z cos ψ
//! ```
//!
//! e^b is the error in the *heading frame*: the fixed frame turned by ψ about the
//! altitude axis, so that x^b is the body's right, y^b up and z^b the body's back
//! (at ψ = 0 it is the fixed frame itself: body x forward = −z_fixed, right = +x_fixed).
//!
//! **Thesis sign.** (5.2) prints R_y(ψ)⁻¹ as `[[c, 0, s], [0, 1, 0], [−s, 0, c]]` and
//! (5.3) follows from it (e^b_x = e_x c + e_z s, e^b_z = e_z c − e_x s). In a right-handed
//! frame with y up that matrix is R_y(+ψ), not its inverse, so with our ψ
//! (counter-clockwise seen from above, `frames.rs`) (5.3) as printed mixes the error
//! with the wrong sign of ψ: at ψ = π/2 (nose towards −x_fixed) a set-point at +x_fixed
//! (behind the drone) would give e^b_z = −1, a nose-down pitch, flying away from it.
//! In general the commanded acceleration is the set-point direction turned by 2ψ:
//! degraded for any ψ ≠ 0, pointing away for |ψ| > π/4. (5.3) is right only
//! if ψ is measured clockwise from above (like the flight controller's yaw about body
//! z down). We follow the mathematics, i.e. (5.1) with the true inverse, which is
//! (5.3) with ψ → −ψ; at ψ = 0 both reduce to chapter 4's controller. The test
//! `thesis_5_3_as_printed_is_the_mirror_heading` pins this.
//!
//! Controller outputs and the signs each command needs (brief conventions: roll + =
//! right side down, pitch + = nose up, yaw_rate + = nose right about body z down,
//! thrust 0..1):
//!
//! * roll = C_x(e^b_x): a set-point to the body's right (e^b_x > 0) needs right side
//!   down, positive roll — positive gains, no sign flip;
//! * pitch = C_z(e^b_z): a set-point behind the body (e^b_z > 0, e.g. farther from the
//!   marker at ψ = 0) needs nose up, positive pitch — no sign flip; towards the marker
//!   (e^b_z < 0) gives nose down, as required;
//! * thrust = hover_thrust + C_y(e^b_y): higher set-point, more thrust;
//! * yaw_rate = −C_ψ(e_ψ): ψ grows counter-clockwise seen from above while a positive
//!   yaw rate turns the nose right (clockwise), dψ/dt ≈ −yaw_rate; so a positive e_ψ
//!   needs a negative yaw rate. This is the one sign flip.
//!
//! The small-angle horizontal acceleration g (roll · right − pitch · forward) is then
//! g k (e^f_x, 0, e^f_z) for equal x/z gains k at every heading (test
//! `acceleration_points_at_the_setpoint_at_any_heading`).
//!
//! Limits: roll, pitch ∈ [−max_angle, max_angle]; yaw_rate ∈ [−max_yaw_rate,
//! max_yaw_rate]; thrust ∈ [thrust_min, thrust_max] (the C_y limits are these minus
//! hover_thrust). Each PID clamps its integral to its output range and stops
//! integrating into saturation (anti-windup, see `pid.rs`).
//!
//! The D terms act on the filtered derivative of the (mixed) error, as in the thesis;
//! the pose's velocity `v_fixed` is not used. With a moving set-point the error
//! derivative is v_d − v, so the D term already reacts to the trajectory's velocity.
//! Not in the thesis, three feed-forward terms (default 0: the thesis's pure PID) are
//! added after the PIDs: `kff_v` tilts with the set-point velocity, `kff_a` tilts (and
//! scales the hover thrust) with the set-point acceleration, `kff_psi` feeds the
//! set-point's heading rate to the yaw rate (docs/control.md).
//!
//! # Flight modes (4.4.2)
//!
//! `mode.autonomous` gates the controller: "the control samples are computed only when
//! the autonomous flight mode is activated", and the integrals are enabled only in
//! autonomous mode and reset when it is switched on (no wind-up discontinuity). While
//! not autonomous the block outputs the neutral command (roll = pitch = yaw_rate = 0,
//! thrust = hover_thrust) and does not step the PIDs: the mixer passes the pilot's
//! sticks through in that mode anyway, and should anything still use the command it
//! levels the drone instead of cutting the motors. When `mode` is not wired the
//! block is always autonomous (the first release counts as the switch-on); when it is
//! wired but nothing has been published yet, the block is not autonomous.
//!
//! # Safe behaviour
//!
//! If the pose is missing or stale (`Io::read_live`: no sample for two periods of its
//! producer, whose process died or hangs), `valid == false`, or its position or heading
//! is non-finite, or the set-point is missing, stale or non-finite, the controller holds ("if the marker is
//! lost the controller holds", DESIGN.md §4): roll = pitch = yaw_rate = 0 and hover
//! thrust, where hover thrust is `hover_thrust` plus the C_y integral (the trim the
//! controller has learned; zero right after a switch-on), so the drone neither tilts
//! nor sinks. The held trim is bounded to ±[`HOLD_TRIM_FRACTION`] of `hover_thrust`
//! (then clamped to the thrust limits): the integral may legitimately hold up to
//! `thrust_max − hover_thrust` while the pose is good (wound up by a climb, a gust, the
//! drone held down), and holding that blind would climb at full thrust; a real trim
//! (battery sag, payload) stays within the bound (docs/faults.md). The PIDs do not integrate during
//! the hold and their derivative memories are cleared, so the return of the pose does
//! not produce a derivative kick. Each held step is counted (`held_steps` on the
//! `health` output, [`ControlRoutine::held_steps`]), non-finite inputs also
//! (`nonfinite_inputs`, [`ControlRoutine::nonfinite_inputs`]). A stale `mode` reads as
//! manual (the mixer's process stopped).
//!
//! # Ports
//!
//! * in `pose` ([`Pose`], required): estimated state, fixed frame;
//! * in `setpoint` ([`Setpoint`], required): Q̄ and ψ_d^f, fixed frame;
//! * in `mode` ([`FlightMode`], optional): the RC switches;
//! * out `command` ([`AttitudeCommand`]).
//!
//! # Parameters
//!
//! `kp_x ki_x kd_x`, `kp_z ki_z kd_z` (rad/m, rad/(m·s), rad/(m/s)), `kp_y ki_y kd_y`
//! (1/m, 1/(m·s), 1/(m/s) of normalised thrust), `kp_psi ki_psi kd_psi` ((rad/s)/rad,
//! 1/s², 1), `tau_d` (s, derivative filter), `max_angle` (rad), `max_yaw_rate` (rad/s),
//! `thrust_min`, `thrust_max`, `hover_thrust` (0..1), `kff_v` (rad/(m/s)), `kff_a`
//! (rad/(m/s²)), `kff_psi` (1). They are written once, in [`FIELDS`] (name, range, unit,
//! default, doc and the [`ControlConfig`] field each sets): the schema, the build and
//! the defaults are derived from it. Default gains suit a 1-1.4 kg
//! quadrotor on an angle-mode FC: horizontally a ≈ g θ, so kp 0.3 rad/m and kd
//! 0.25 rad/(m/s) give ω_n = √(g·0.3) ≈ 1.7 rad/s, ζ ≈ 0.7; vertically, with a thrust to
//! weight ratio near 3, a ≈ 3 g Δthrust, so kp_y 0.1 /m, kd_y 0.08 /(m/s) give the same
//! dynamics. They are starting points for tuning in the graph file.

use crate::pid::{Pid, PidError, PidGains};
use crate::pid3d::{Pid3d, Pid3dOutput};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::{rot_heading, wrap_pi};
use dart_framework::msg::{AttitudeCommand, FlightMode, Health, Pose, Setpoint};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::Vector3;

const POSE: In<Pose> = In::new(0, "pose", "estimated pose, fixed frame").required();
const SETPOINT: In<Setpoint> = In::new(1, "setpoint", "set-point Q̄, ψ_d, fixed frame").required();
const MODE: In<FlightMode> = In::new(2, "mode", "flight modes; unwired: always autonomous");
const COMMAND: Out<AttitudeCommand> =
    Out::new(0, "command", "attitude/thrust command to the mixer");
const HELD_STEPS: Counter = Counter::new(
    0,
    "held_steps",
    "autonomous steps that held: pose or set-point missing, invalid or non-finite",
);
const NONFINITE_INPUTS: Counter = Counter::new(
    1,
    "nonfinite_inputs",
    "autonomous steps whose pose or set-point held a NaN or infinity",
);
const HEALTH: Out<Health> = Out::health(1, &[HELD_STEPS.spec(), NONFINITE_INPUTS.spec()]);

const GAIN: ParamKind = ParamKind::Float {
    min: 0.0,
    max: 20.0,
};
const UNIT: ParamKind = ParamKind::Float { min: 0.0, max: 1.0 };
const FF: ParamKind = ParamKind::Float { min: 0.0, max: 1.0 };

/// One parameter of the routine: its schema and the field of [`ControlConfig`] it sets.
pub struct Field {
    pub spec: ParamSpec,
    pub field: fn(&mut ControlConfig) -> &mut f64,
}

const fn field(
    name: &'static str,
    kind: ParamKind,
    unit: &'static str,
    default: &'static str,
    doc: &'static str,
    field: fn(&mut ControlConfig) -> &mut f64,
) -> Field {
    Field {
        spec: ParamSpec::new(name, kind, unit).default(default).doc(doc),
        field,
    }
}

/// The parameters, written once: name, range, unit, default, doc and the field each
/// sets. The parameter schema ([`SPEC`]`.params`), [`ControlConfig::from_params`] and
/// [`ControlConfig::default`] are derived from this table.
#[rustfmt::skip]
pub const FIELDS: [Field; 21] = [
    field("kp_x", GAIN, "rad/m", "0.3", "C_x proportional gain (roll per metre of error to the right)", |c| &mut c.x.kp),
    field("ki_x", GAIN, "rad/(m s)", "0.05", "C_x integral gain", |c| &mut c.x.ki),
    field("kd_x", GAIN, "rad/(m/s)", "0.25", "C_x derivative gain", |c| &mut c.x.kd),
    field("kp_y", GAIN, "1/m", "0.1", "C_y proportional gain (normalised thrust per metre of altitude error)", |c| &mut c.y.kp),
    field("ki_y", GAIN, "1/(m s)", "0.03", "C_y integral gain", |c| &mut c.y.ki),
    field("kd_y", GAIN, "1/(m/s)", "0.08", "C_y derivative gain", |c| &mut c.y.kd),
    field("kp_z", GAIN, "rad/m", "0.3", "C_z proportional gain (pitch per metre of error behind the body)", |c| &mut c.z.kp),
    field("ki_z", GAIN, "rad/(m s)", "0.05", "C_z integral gain", |c| &mut c.z.ki),
    field("kd_z", GAIN, "rad/(m/s)", "0.25", "C_z derivative gain", |c| &mut c.z.kd),
    field("kp_psi", GAIN, "1/s", "1.0", "C_psi proportional gain (yaw rate per radian of heading error)", |c| &mut c.psi.kp),
    field("ki_psi", GAIN, "1/s^2", "0.0", "C_psi integral gain", |c| &mut c.psi.ki),
    field("kd_psi", GAIN, "1", "0.0", "C_psi derivative gain", |c| &mut c.psi.kd),
    field("tau_d", ParamKind::Float { min: 0.0, max: 2.0 }, "s", "0.05", "time constant of the first-order filter on every derivative", |c| &mut c.tau_d),
    field("max_angle", ParamKind::Float { min: 0.0, max: 1.2 }, "rad", "0.5235987755982988", "roll and pitch limit (30 deg)", |c| &mut c.max_angle),
    field("max_yaw_rate", ParamKind::Float { min: 0.0, max: 10.0 }, "rad/s", "1.0", "yaw-rate limit", |c| &mut c.max_yaw_rate),
    field("thrust_min", UNIT, "1", "0.1", "lowest thrust command", |c| &mut c.thrust_min),
    field("thrust_max", UNIT, "1", "0.9", "highest thrust command", |c| &mut c.thrust_max),
    field("hover_thrust", UNIT, "1", "0.4", "thrust that holds the drone's weight; C_y acts around it", |c| &mut c.hover_thrust),
    field("kff_v", ParamKind::Float { min: 0.0, max: 2.0 }, "rad/(m/s)", "0.0", "tilt feed-forward of the set-point velocity (drag / (m g)); 0 = thesis PID only", |c| &mut c.kff_v),
    field("kff_psi", FF, "1", "0.0", "fraction of the set-point's heading rate fed forward to the yaw rate", |c| &mut c.kff_psi),
    field("kff_a", FF, "rad/(m/s^2)", "0.0", "tilt feed-forward of the set-point acceleration (1/g = 0.102); 0 = thesis PID only", |c| &mut c.kff_a),
];

/// The schema of [`FIELDS`], in its order.
const PARAMS: [ParamSpec; FIELDS.len()] = {
    let mut out = [FIELDS[0].spec; FIELDS.len()];
    let mut i = 0;
    while i < FIELDS.len() {
        out[i] = FIELDS[i].spec;
        i += 1;
    }
    out
};

pub const SPEC: BlockSpec = BlockSpec {
    kind: "control_routine",
    doc: "Position/heading controller (4.3, 5.4, Fig. 4.2, 5.3): four decoupled PIDs on the \
          heading-mixed error e^b = R_y(psi)^-1 e^f (5.1; (5.3) as printed has the sign of psi \
          reversed) give roll, pitch, thrust and yaw rate for an angle-mode FC, plus optional \
          feed-forward of the set-point's velocity, acceleration and heading rate; integrals \
          only in autonomous mode, reset at switch-on; holds level at hover thrust on an \
          invalid pose.",
    inputs: &[POSE.spec(), SETPOINT.spec(), MODE.spec()],
    outputs: &[COMMAND.spec(), HEALTH.spec()],
    params: &PARAMS,
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 22,
    build,
    portable: true,
};

/// Gains, limits and trims of the control routine (SI units, see the module doc), one
/// field per entry of [`FIELDS`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlConfig {
    pub x: PidGains,
    pub y: PidGains,
    pub z: PidGains,
    pub psi: PidGains,
    pub tau_d: f64,
    pub max_angle: f64,
    pub max_yaw_rate: f64,
    pub thrust_min: f64,
    pub thrust_max: f64,
    pub hover_thrust: f64,
    /// Tilt feed-forward of the set-point velocity, rad per m/s (0: the thesis's pure PID).
    pub kff_v: f64,
    /// Fraction of the set-point's heading rate fed forward to the yaw rate (0..1).
    pub kff_psi: f64,
    /// Tilt feed-forward of the set-point acceleration, rad per m/s² (1/g = 0.102 is exact
    /// for small angles); the vertical part scales the hover thrust the same way.
    pub kff_a: f64,
}

impl Default for ControlConfig {
    /// The parameter defaults (the `default` column of [`FIELDS`]).
    fn default() -> Self {
        let mut c = Self::ZERO;
        for f in &FIELDS {
            // every default is a plain number (test `fields_cover_the_config`)
            if let Some(v) = f.spec.default.and_then(|t| t.parse::<f64>().ok()) {
                *(f.field)(&mut c) = v;
            }
        }
        c
    }
}

impl ControlConfig {
    /// Everything zero: the start that [`FIELDS`] fills in.
    const ZERO: Self = Self {
        x: PidGains::new(0.0, 0.0, 0.0),
        y: PidGains::new(0.0, 0.0, 0.0),
        z: PidGains::new(0.0, 0.0, 0.0),
        psi: PidGains::new(0.0, 0.0, 0.0),
        tau_d: 0.0,
        max_angle: 0.0,
        max_yaw_rate: 0.0,
        thrust_min: 0.0,
        thrust_max: 0.0,
        hover_thrust: 0.0,
        kff_v: 0.0,
        kff_psi: 0.0,
        kff_a: 0.0,
    };

    /// The configuration from validated parameters: each entry of [`FIELDS`], then the
    /// checks that involve two of them (thrust limits, hover thrust inside them).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut cfg = Self::ZERO;
        for f in &FIELDS {
            *(f.field)(&mut cfg) = p.f64(f.spec.name)?;
        }
        if cfg.thrust_min > cfg.thrust_max {
            return Err(ParamError::new(
                "thrust_min",
                format!(
                    "thrust_min {} is above thrust_max {}",
                    cfg.thrust_min, cfg.thrust_max
                ),
            ));
        }
        if !(cfg.thrust_min..=cfg.thrust_max).contains(&cfg.hover_thrust) {
            return Err(ParamError::new(
                "hover_thrust",
                format!(
                    "hover_thrust {} is outside [thrust_min, thrust_max] = [{}, {}]",
                    cfg.hover_thrust, cfg.thrust_min, cfg.thrust_max
                ),
            ));
        }
        Ok(cfg)
    }
}

/// The mixed error of (5.1): e^b = R_y(ψ)⁻¹ e^f, in the heading frame (x right, y up,
/// z back of the body). See the module doc for why this is not (5.3) as printed.
pub fn error_heading_from_fixed(e_fixed: &Vector3<f64>, psi: f64) -> Vector3<f64> {
    rot_heading(psi).inverse() * e_fixed
}

/// Largest thrust trim the hold keeps, as a fraction of `hover_thrust` (module doc,
/// "Safe behaviour"): thrust goes with the square of the battery voltage, so a pack
/// sagging by 10 % over a flight needs a trim near +20 %; more than that is wind-up.
pub const HOLD_TRIM_FRACTION: f64 = 0.2;

/// The neutral command: level, no yaw rate, hover thrust.
pub fn neutral(hover_thrust: f64) -> AttitudeCommand {
    AttitudeCommand {
        roll: 0.0,
        pitch: 0.0,
        yaw_rate: 0.0,
        thrust: hover_thrust,
    }
}

/// The control routine (level 1).
pub struct ControlRoutine {
    pids: Pid3d,
    cfg: ControlConfig,
    /// Heading and velocity of the previous set-point, for the rate feed-forwards.
    prev_psi_d: Option<f64>,
    prev_v_d: Option<Vector3<f64>>,
    was_autonomous: bool,
    held_steps: u64,
    nonfinite_inputs: u64,
    switch_ons: u64,
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let cfg = ControlConfig::from_params(p)?;
    ControlRoutine::new(&cfg)
        .map(|c| Box::new(c) as Box<dyn Block>)
        .map_err(|e| ParamError::new("tau_d", e.to_string()))
}

impl ControlRoutine {
    pub fn new(cfg: &ControlConfig) -> Result<Self, PidError> {
        let a = cfg.max_angle;
        let r = cfg.max_yaw_rate;
        let h = cfg.hover_thrust;
        let tau = cfg.tau_d;
        let pids = Pid3d::new(
            Pid::new(cfg.x, tau, -a, a)?,
            Pid::new(cfg.y, tau, cfg.thrust_min - h, cfg.thrust_max - h)?,
            Pid::new(cfg.z, tau, -a, a)?,
            Pid::new(cfg.psi, tau, -r, r)?,
        );
        Ok(Self {
            pids,
            cfg: *cfg,
            prev_psi_d: None,
            prev_v_d: None,
            was_autonomous: false,
            held_steps: 0,
            nonfinite_inputs: 0,
            switch_ons: 0,
        })
    }

    /// Steps in autonomous mode that held (pose or set-point missing, invalid or non-finite).
    pub fn held_steps(&self) -> u64 {
        self.held_steps
    }

    /// Steps in autonomous mode whose pose or set-point held a NaN or infinity.
    pub fn nonfinite_inputs(&self) -> u64 {
        self.nonfinite_inputs
    }

    /// How many times autonomous mode was switched on (integrals reset).
    pub fn switch_ons(&self) -> u64 {
        self.switch_ons
    }

    /// The controllers (levels 2 and 3), for inspection.
    pub fn pids(&self) -> &Pid3d {
        &self.pids
    }

    /// The hold command: level, hover thrust including the learned C_y trim, the trim
    /// bounded to ±[`HOLD_TRIM_FRACTION`] of the hover thrust.
    fn hold(&self) -> AttitudeCommand {
        let lim = HOLD_TRIM_FRACTION * self.cfg.hover_thrust;
        let trim = self.pids.y.integral().clamp(-lim, lim);
        neutral((self.cfg.hover_thrust + trim).clamp(self.cfg.thrust_min, self.cfg.thrust_max))
    }

    /// One release: `autonomous` from the mode switch, the latest pose and set-point
    /// (if any), sample time `dt` s. Returns the command.
    pub fn update(
        &mut self,
        autonomous: bool,
        pose: Option<&Pose>,
        setpoint: Option<&Setpoint>,
        dt: f64,
    ) -> AttitudeCommand {
        if !autonomous {
            self.prev_psi_d = None;
            self.prev_v_d = None;
            self.was_autonomous = false;
            self.pids.set_integral_enabled(false);
            return neutral(self.cfg.hover_thrust);
        }
        if !self.was_autonomous {
            // switch-on (4.4.2): clear and enable the integrals
            self.was_autonomous = true;
            self.switch_ons += 1;
            self.pids.reset();
            self.pids.set_integral_enabled(true);
        }
        let pose_ok = pose.filter(|p| p.p_fixed.iter().all(|v| v.is_finite()) && p.psi.is_finite());
        let sp_ok =
            setpoint.filter(|s| s.p_fixed.iter().all(|v| v.is_finite()) && s.psi.is_finite());
        let nonfinite =
            (pose.is_some() && pose_ok.is_none()) || (setpoint.is_some() && sp_ok.is_none());
        let (Some(pose), Some(sp)) = (pose_ok.filter(|p| p.valid), sp_ok) else {
            self.held_steps += 1;
            if nonfinite {
                self.nonfinite_inputs += 1;
            }
            self.pids.reset_derivative();
            self.prev_psi_d = None;
            self.prev_v_d = None;
            return self.hold();
        };
        let e_fixed = sp.p_fixed - pose.p_fixed;
        let e_b = error_heading_from_fixed(&e_fixed, pose.psi);
        let e_psi = wrap_pi(sp.psi - pose.psi);
        let Pid3dOutput { u, u_psi } = self.pids.step(&e_b, e_psi, dt);
        // feed-forward (not in the thesis): the tilt that holds the set-point's velocity
        // against drag, mixed like the error, and the set-point's own heading rate
        let v_b = error_heading_from_fixed(&sp.v_fixed, pose.psi);
        let psi_rate_d = match self.prev_psi_d.replace(sp.psi) {
            Some(prev) if dt > 0.0 && sp.v_fixed.iter().all(|v| v.is_finite()) => {
                wrap_pi(sp.psi - prev) / dt
            }
            _ => 0.0,
        };
        let acc_d = match self.prev_v_d.replace(sp.v_fixed) {
            Some(prev) if dt > 0.0 => (sp.v_fixed - prev) / dt,
            _ => Vector3::zeros(),
        };
        let a_b = error_heading_from_fixed(&acc_d, pose.psi);
        let (a, r) = (self.cfg.max_angle, self.cfg.max_yaw_rate);
        let ff = |x: f64| if x.is_finite() { x } else { 0.0 };
        let tilt_x = self.cfg.kff_v * v_b.x + self.cfg.kff_a * a_b.x;
        let tilt_z = self.cfg.kff_v * v_b.z + self.cfg.kff_a * a_b.z;
        let thrust_ff = self.cfg.hover_thrust * self.cfg.kff_a * a_b.y;
        AttitudeCommand {
            roll: (u.x + ff(tilt_x)).clamp(-a, a),
            pitch: (u.z + ff(tilt_z)).clamp(-a, a),
            yaw_rate: (-u_psi - ff(self.cfg.kff_psi * psi_rate_d)).clamp(-r, r),
            thrust: (self.cfg.hover_thrust + u.y + ff(thrust_ff))
                .clamp(self.cfg.thrust_min, self.cfg.thrust_max),
        }
    }
}

impl Block for ControlRoutine {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        // a stale input (its producer stopped: `Io::read_live`) reads as missing: no
        // pose or no set-point holds, no mode is manual
        let autonomous = if io.is_wired(MODE) {
            io.read_live(MODE).is_some_and(|m| m.autonomous)
        } else {
            true
        };
        let (pose, setpoint) = (io.read_live(POSE), io.read_live(SETPOINT));
        let cmd = self.update(autonomous, pose, setpoint, ctx.period_s());
        io.write(COMMAND, cmd);
        io.count_to(HELD_STEPS, self.held_steps);
        io.count_to(NONFINITE_INPUTS, self.nonfinite_inputs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use dart_framework::msg::frames::q_fixed_body_level;
    use dart_framework::msg::{AnySlot, MsgType, Slot};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    const DT: f64 = 1.0 / 22.0;

    /// P-only gains (kp_x = kp_z = 0.3, kp_y = 0.1, kp_psi = 1), wide limits.
    fn p_only() -> ControlConfig {
        ControlConfig {
            x: PidGains::new(0.3, 0.0, 0.0),
            y: PidGains::new(0.1, 0.0, 0.0),
            z: PidGains::new(0.3, 0.0, 0.0),
            psi: PidGains::new(1.0, 0.0, 0.0),
            max_angle: 1.0,
            max_yaw_rate: 5.0,
            thrust_min: 0.0,
            thrust_max: 1.0,
            hover_thrust: 0.4,
            ..ControlConfig::default()
        }
    }

    fn pose(p: Vector3<f64>, psi: f64) -> Pose {
        Pose {
            p_fixed: p,
            psi,
            q_fixed_body: q_fixed_body_level(psi),
            valid: true,
            ..Pose::default()
        }
    }

    fn sp(p: Vector3<f64>, psi: f64) -> Setpoint {
        Setpoint {
            p_fixed: p,
            v_fixed: Vector3::zeros(),
            psi,
        }
    }

    /// One P-only step with the drone at the origin, heading ψ, set-point `e_f`.
    fn cmd_for(e_f: Vector3<f64>, psi: f64, psi_d: f64) -> AttitudeCommand {
        let mut c = ControlRoutine::new(&p_only()).unwrap();
        c.update(
            true,
            Some(&pose(Vector3::zeros(), psi)),
            Some(&sp(e_f, psi_d)),
            DT,
        )
    }

    /// (5.3) exactly as printed in the thesis.
    fn eq_5_3_as_printed(e: &Vector3<f64>, psi: f64) -> Vector3<f64> {
        Vector3::new(
            e.x * libm::cos(psi) + e.z * libm::sin(psi),
            e.y,
            e.z * libm::cos(psi) - e.x * libm::sin(psi),
        )
    }

    #[test]
    fn feed_forward_of_setpoint_velocity_and_heading_rate() {
        let cfg = ControlConfig {
            kff_v: 0.1,
            kff_psi: 1.0,
            ..p_only()
        };
        let mut c = ControlRoutine::new(&cfg).unwrap();
        let moving = |_psi: f64, psi_d: f64| Setpoint {
            p_fixed: Vector3::new(0.0, 0.0, 4.0),
            v_fixed: Vector3::new(1.0, 0.0, 0.0),
            psi: psi_d,
        };
        // zero error, set-point moving right at 1 m/s, facing the marker: roll 0.1 rad
        let p0 = pose(Vector3::new(0.0, 0.0, 4.0), 0.0);
        let cmd = c.update(true, Some(&p0), Some(&moving(0.0, 0.0)), DT);
        assert_relative_eq!(cmd.roll, 0.1, epsilon = 1e-12);
        assert_relative_eq!(cmd.pitch, 0.0, epsilon = 1e-12);
        // heading set-point turning by 0.05 rad per release: yaw rate -(0.05 * 22) rad/s
        // (dψ/dt = -yaw_rate); the P part sees the 0.05 rad error: -1.0 * 0.05
        let cmd = c.update(true, Some(&p0), Some(&moving(0.0, 0.05)), DT);
        assert_relative_eq!(cmd.yaw_rate, -0.05 * 22.0 - 0.05, epsilon = 1e-9);
        // set-point accelerating towards the marker (-z) by 0.5 m/s² over one release:
        // nose down by kff_a * 0.5 on top of the velocity term
        let cfg_a = ControlConfig { kff_a: 0.1, ..cfg };
        let mut ca = ControlRoutine::new(&cfg_a).unwrap();
        let still = Setpoint {
            v_fixed: Vector3::zeros(),
            ..moving(0.0, 0.0)
        };
        ca.update(true, Some(&p0), Some(&still), DT);
        let accel = Setpoint {
            v_fixed: Vector3::new(0.0, 0.0, -0.5 * DT),
            ..still
        };
        let cmd = ca.update(true, Some(&p0), Some(&accel), DT);
        assert_relative_eq!(cmd.pitch, -0.1 * 0.5 - 0.1 * 0.5 * DT, epsilon = 1e-12);
        // nose towards -x (ψ = π/2): the same set-point velocity is behind the body,
        // feed-forward is nose-up pitch
        let mut c = ControlRoutine::new(&cfg).unwrap();
        let p1 = pose(Vector3::new(0.0, 0.0, 4.0), FRAC_PI_2);
        let cmd = c.update(true, Some(&p1), Some(&moving(FRAC_PI_2, FRAC_PI_2)), DT);
        assert_relative_eq!(cmd.pitch, 0.1, epsilon = 1e-12);
        assert_relative_eq!(cmd.roll, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn heading_zero_is_chapter_4() {
        // set-point 0.2 m right, 0.1 m up, 0.5 m towards the marker
        let c = cmd_for(Vector3::new(0.2, 0.1, -0.5), 0.0, 0.0);
        assert_relative_eq!(c.roll, 0.06, epsilon = 1e-15); // right side down
        assert_relative_eq!(c.pitch, -0.15, epsilon = 1e-15); // nose down: towards −z
        assert_relative_eq!(c.thrust, 0.41, epsilon = 1e-15);
        assert_eq!(c.yaw_rate, 0.0);
    }

    #[test]
    fn heading_quarter_turn_left() {
        // ψ = π/2: nose towards −x_fixed, right towards −z_fixed, back towards +x_fixed
        let c = cmd_for(Vector3::new(1.0, 0.0, 0.0), FRAC_PI_2, FRAC_PI_2);
        assert_relative_eq!(c.roll, 0.0, epsilon = 1e-15);
        assert_relative_eq!(c.pitch, 0.3, epsilon = 1e-15); // behind: nose up
        let c = cmd_for(Vector3::new(0.0, 0.0, -1.0), FRAC_PI_2, FRAC_PI_2);
        assert_relative_eq!(c.roll, 0.3, epsilon = 1e-15); // to the right
        assert_relative_eq!(c.pitch, 0.0, epsilon = 1e-15);
    }

    #[test]
    fn heading_minus_eighth_turn() {
        // ψ = −π/4: forward (√½, 0, −√½), right (√½, 0, √½). A set-point at +x is
        // half forward, half right: roll +0.3·√½, pitch −0.3·√½.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let c = cmd_for(Vector3::new(1.0, 0.0, 0.0), -FRAC_PI_4, -FRAC_PI_4);
        assert_relative_eq!(c.roll, 0.3 * h, epsilon = 1e-15);
        assert_relative_eq!(c.pitch, -0.3 * h, epsilon = 1e-15);
        // a set-point at +z (away from the marker) is behind-right: roll +, pitch +
        let c = cmd_for(Vector3::new(0.0, 0.0, 2.0), -FRAC_PI_4, -FRAC_PI_4);
        assert_relative_eq!(c.roll, 0.6 * h, epsilon = 1e-15);
        assert_relative_eq!(c.pitch, 0.6 * h, epsilon = 1e-15);
    }

    #[test]
    fn thesis_5_3_as_printed_is_the_mirror_heading() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..100 {
            let e = Vector3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let psi = rng.random_range(-PI..PI);
            let ours = error_heading_from_fixed(&e, psi);
            assert!((ours - eq_5_3_as_printed(&e, -psi)).norm() < 1e-12);
            assert!((eq_5_3_as_printed(&e, 0.0) - e).norm() < 1e-15);
            // used as printed, the commanded horizontal acceleration is the set-point
            // direction turned by 2ψ
            let b = eq_5_3_as_printed(&e, psi);
            let q = q_fixed_body_level(psi);
            let a = (q * Vector3::y()) * b.x - (q * Vector3::x()) * b.z;
            let e_h = Vector3::new(e.x, 0.0, e.z);
            assert!((a - rot_heading(2.0 * psi) * e_h).norm() < 1e-12);
        }
        // at ψ = π/2 the printed form would pitch nose-down away from a set-point behind
        let printed = eq_5_3_as_printed(&Vector3::new(1.0, 0.0, 0.0), FRAC_PI_2);
        assert_relative_eq!(printed.z, -1.0, epsilon = 1e-15);
    }

    #[test]
    fn acceleration_points_at_the_setpoint_at_any_heading() {
        // small-angle model: horizontal thrust = g (roll · right − pitch · forward),
        // right and forward from frames.rs, independent of the mixing formula
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let e = Vector3::new(
                rng.random_range(-1.0..1.0),
                0.0,
                rng.random_range(-1.0..1.0),
            );
            let psi = rng.random_range(-PI..PI);
            let c = cmd_for(e, psi, psi);
            let q = q_fixed_body_level(psi);
            let a = (q * Vector3::y()) * c.roll - (q * Vector3::x()) * c.pitch;
            assert!((a - 0.3 * e).norm() < 1e-12, "psi {psi} e {e:?} a {a:?}");
        }
    }

    #[test]
    fn mirrored_error_mirrors_roll() {
        // mirror about the x = 0 plane: e_x → −e_x, ψ → −ψ, ψ_d → −ψ_d
        let e = Vector3::new(0.4, -0.2, 0.7);
        let m = Vector3::new(-0.4, -0.2, 0.7);
        for psi in [0.0, 0.7, -2.0] {
            let a = cmd_for(e, psi, psi + 0.3);
            let b = cmd_for(m, -psi, -psi - 0.3);
            assert_relative_eq!(a.roll, -b.roll, epsilon = 1e-15);
            assert_relative_eq!(a.pitch, b.pitch, epsilon = 1e-15);
            assert_relative_eq!(a.thrust, b.thrust, epsilon = 1e-15);
            assert_relative_eq!(a.yaw_rate, -b.yaw_rate, epsilon = 1e-15);
            assert!(a.roll.abs() > 0.01);
        }
    }

    #[test]
    fn yaw_rate_sign_and_wrap() {
        // ψ_d above ψ: ψ must grow (counter-clockwise), i.e. nose left, negative yaw rate
        let c = cmd_for(Vector3::zeros(), 0.1, 0.4);
        assert_relative_eq!(c.yaw_rate, -0.3, epsilon = 1e-15);
        // across ±π: from 3.0 to −3.0 is +0.283 rad the short way
        let c = cmd_for(Vector3::zeros(), 3.0, -3.0);
        assert_relative_eq!(c.yaw_rate, -(2.0 * PI - 6.0), epsilon = 1e-12);
        // and dψ/dt = −yaw_rate reduces |e_ψ| (one small Euler step)
        let psi1 = 3.0 - c.yaw_rate * 0.01;
        assert!(wrap_pi(-3.0 - psi1).abs() < wrap_pi(-3.0 - 3.0).abs());
    }

    #[test]
    fn limits_hold() {
        let cfg = ControlConfig::default();
        let mut c = ControlRoutine::new(&cfg).unwrap();
        let out = c.update(
            true,
            Some(&pose(Vector3::zeros(), 0.0)),
            Some(&sp(Vector3::new(100.0, 100.0, -100.0), 3.0)),
            DT,
        );
        assert_eq!(out.roll, cfg.max_angle);
        assert_eq!(out.pitch, -cfg.max_angle);
        assert_eq!(out.thrust, cfg.thrust_max);
        assert_eq!(out.yaw_rate, -cfg.max_yaw_rate);
        let out = c.update(
            true,
            Some(&pose(Vector3::zeros(), 0.0)),
            Some(&sp(Vector3::new(-100.0, -100.0, 100.0), -3.0)),
            DT,
        );
        assert_eq!(out.roll, -cfg.max_angle);
        assert_eq!(out.pitch, cfg.max_angle);
        assert_eq!(out.thrust, cfg.thrust_min);
        assert_eq!(out.yaw_rate, cfg.max_yaw_rate);
    }

    fn cfg_integral() -> ControlConfig {
        ControlConfig {
            x: PidGains::new(0.3, 0.1, 0.0),
            y: PidGains::new(0.1, 0.2, 0.0),
            ..p_only()
        }
    }

    #[test]
    fn integral_resets_when_autonomous_switches_on() {
        let mut c = ControlRoutine::new(&cfg_integral()).unwrap();
        let p = pose(Vector3::zeros(), 0.0);
        let s = sp(Vector3::new(0.1, 0.05, 0.0), 0.0);
        let mut out = AttitudeCommand::default();
        for _ in 0..20 {
            out = c.update(true, Some(&p), Some(&s), DT);
        }
        // roll = kp e + ki e N T
        assert_relative_eq!(out.roll, 0.03 + 0.1 * 0.1 * 20.0 * DT, epsilon = 1e-12);
        assert_relative_eq!(
            out.thrust,
            0.4 + 0.005 + 0.2 * 0.05 * 20.0 * DT,
            epsilon = 1e-12
        );
        // pilot mode: neutral, integrals not charged
        for _ in 0..50 {
            assert_eq!(c.update(false, Some(&p), Some(&s), DT), neutral(0.4));
        }
        assert_relative_eq!(
            c.pids().integrals()[0],
            0.1 * 0.1 * 20.0 * DT,
            epsilon = 1e-12
        );
        // switch-on: integrals start again from zero
        let out = c.update(true, Some(&p), Some(&s), DT);
        assert_relative_eq!(out.roll, 0.03 + 0.1 * 0.1 * DT, epsilon = 1e-12);
        assert_relative_eq!(out.thrust, 0.4 + 0.005 + 0.2 * 0.05 * DT, epsilon = 1e-12);
        assert_eq!(c.switch_ons(), 2);
    }

    #[test]
    fn holds_level_on_an_invalid_pose() {
        let mut c = ControlRoutine::new(&cfg_integral()).unwrap();
        let s = sp(Vector3::new(0.1, 0.05, 0.0), 0.0);
        for _ in 0..10 {
            c.update(true, Some(&pose(Vector3::zeros(), 0.0)), Some(&s), DT);
        }
        let i = c.pids().integrals();
        let trim = 0.4 + i[1];
        assert!(i[1] > 0.0);
        let lost = Pose {
            valid: false,
            ..pose(Vector3::new(5.0, 5.0, 5.0), 1.0)
        };
        let nan = pose(Vector3::new(f64::NAN, 0.0, 0.0), 0.0);
        let inf_psi = pose(Vector3::zeros(), f64::INFINITY);
        for p in [Some(&lost), Some(&nan), Some(&inf_psi), None] {
            let out = c.update(true, p, Some(&s), DT);
            assert_eq!((out.roll, out.pitch, out.yaw_rate), (0.0, 0.0, 0.0));
            assert_relative_eq!(out.thrust, trim, epsilon = 1e-15);
        }
        // a NaN set-point holds too
        let bad_sp = sp(Vector3::new(0.0, f64::NAN, 0.0), 0.0);
        let out = c.update(true, Some(&pose(Vector3::zeros(), 0.0)), Some(&bad_sp), DT);
        assert_relative_eq!(out.thrust, trim, epsilon = 1e-15);
        assert_eq!(c.held_steps(), 5);
        assert_eq!(c.nonfinite_inputs(), 3);
        assert_eq!(c.pids().integrals(), i, "no integration while holding");
        // the pose returns: P + I with one more increment, and no derivative kick
        let out = c.update(true, Some(&pose(Vector3::zeros(), 0.0)), Some(&s), DT);
        assert_relative_eq!(out.roll, 0.03 + i[0] + 0.1 * 0.1 * DT, epsilon = 1e-12);
    }

    #[test]
    fn held_trim_is_bounded_after_a_wound_up_integral() {
        // the drone held 0.5 m below its set-point for 30 s: C_y's integral charges up
        // to its anti-windup limit, thrust_max − P − hover = 1 − 0.05 − 0.4 = 0.55
        let mut c = ControlRoutine::new(&cfg_integral()).unwrap();
        let p = pose(Vector3::zeros(), 0.0);
        let up = sp(Vector3::new(0.0, 0.5, 0.0), 0.0);
        for _ in 0..660 {
            c.update(true, Some(&p), Some(&up), DT);
        }
        assert!(c.pids().integrals()[1] > 0.54, "{:?}", c.pids().integrals());
        let lost = Pose { valid: false, ..p };
        let out = c.update(true, Some(&lost), Some(&up), DT);
        assert_eq!((out.roll, out.pitch, out.yaw_rate), (0.0, 0.0, 0.0));
        // held: 0.4 (1 + 0.2), not 0.95
        assert_relative_eq!(
            out.thrust,
            0.4 * (1.0 + HOLD_TRIM_FRACTION),
            epsilon = 1e-15
        );
        // and held up: the integral winds down to −0.35, the hold keeps 0.4 (1 − 0.2)
        let mut c = ControlRoutine::new(&cfg_integral()).unwrap();
        let down = sp(Vector3::new(0.0, -0.5, 0.0), 0.0);
        for _ in 0..660 {
            c.update(true, Some(&p), Some(&down), DT);
        }
        let i = c.pids().integrals();
        assert!(i[1] < -0.34, "{i:?}");
        let out = c.update(true, None, Some(&down), DT);
        assert_relative_eq!(
            out.thrust,
            0.4 * (1.0 - HOLD_TRIM_FRACTION),
            epsilon = 1e-15
        );
        // the integral itself is kept: the learned trim returns with the pose
        assert_eq!(c.pids().integrals(), i);
    }

    #[test]
    fn derivative_uses_the_filtered_error_rate() {
        // error shrinking at 0.5 m/s along x (drone flying towards the set-point)
        let cfg = ControlConfig {
            x: PidGains::new(0.0, 0.0, 0.25),
            tau_d: 0.0,
            ..p_only()
        };
        let mut c = ControlRoutine::new(&cfg).unwrap();
        let s = sp(Vector3::new(1.0, 0.0, 0.0), 0.0);
        c.update(true, Some(&pose(Vector3::zeros(), 0.0)), Some(&s), DT);
        let out = c.update(
            true,
            Some(&pose(Vector3::new(0.5 * DT, 0.0, 0.0), 0.0)),
            Some(&s),
            DT,
        );
        assert_relative_eq!(out.roll, -0.125, epsilon = 1e-12); // kd · (−0.5 m/s): braking
    }

    #[test]
    fn thrust_limits_are_checked_at_build() {
        let bad = Params::resolve(SPEC.params, &[("hover_thrust", "0.95")]).unwrap();
        let ctx = BuildContext {
            name: "c".into(),
            rate_hz: 22,
            base_hz: 6600,
        };
        let e = (SPEC.build)(&bad, &ctx).err().unwrap();
        assert_eq!(e.param, "hover_thrust");
        let bad = Params::resolve(SPEC.params, &[("thrust_min", "0.95")]).unwrap();
        assert_eq!((SPEC.build)(&bad, &ctx).err().unwrap().param, "thrust_min");
        let ok = Params::resolve(SPEC.params, &[]).unwrap();
        assert!((SPEC.build)(&ok, &ctx).is_ok());
    }

    #[test]
    fn fields_cover_the_config() {
        // every entry of FIELDS sets its own f64 of ControlConfig, and together they set
        // all of them: the offsets are exactly 0, 8, 16, ... (no field forgotten, none
        // set twice)
        assert_eq!(
            std::mem::size_of::<ControlConfig>(),
            FIELDS.len() * std::mem::size_of::<f64>()
        );
        let mut c = ControlConfig::ZERO;
        let base = &c as *const ControlConfig as usize;
        let mut offsets: Vec<usize> = FIELDS
            .iter()
            .map(|f| (f.field)(&mut c) as *mut f64 as usize - base)
            .collect();
        offsets.sort_unstable();
        let expected: Vec<usize> = (0..FIELDS.len()).map(|i| i * 8).collect();
        assert_eq!(offsets, expected);
        // the schema is the table, and the defaults read from it agree with the
        // parameter parser's
        assert_eq!(SPEC.params.len(), FIELDS.len());
        for (p, f) in SPEC.params.iter().zip(&FIELDS) {
            assert_eq!(p.name, f.spec.name);
            assert!(p.default.unwrap().parse::<f64>().is_ok(), "{}", p.name);
        }
        let p = Params::resolve(SPEC.params, &[]).unwrap();
        let d = ControlConfig::default();
        assert_eq!(ControlConfig::from_params(&p).unwrap(), d);
        assert_eq!((d.x.kp, d.z.kd, d.y.ki), (0.3, 0.25, 0.03));
        assert_eq!(d.max_angle, 30f64.to_radians());
        // each parameter reaches its own field: entry i set to 0.01 (i + 1), except the
        // thrusts (thrust_min <= hover_thrust <= thrust_max must hold)
        let thrust = |n: &str| n.starts_with("thrust_") || n == "hover_thrust";
        let value = |i: usize| 0.01 * (i + 1) as f64;
        let given: Vec<(&str, String)> = FIELDS
            .iter()
            .enumerate()
            .filter(|(_, f)| !thrust(f.spec.name))
            .map(|(i, f)| (f.spec.name, value(i).to_string()))
            .collect();
        let pairs: Vec<(&str, &str)> = given.iter().map(|(n, v)| (*n, v.as_str())).collect();
        let p = Params::resolve(SPEC.params, &pairs).unwrap();
        let mut cfg = ControlConfig::from_params(&p).unwrap();
        for (i, f) in FIELDS
            .iter()
            .enumerate()
            .filter(|(_, f)| !thrust(f.spec.name))
        {
            assert_eq!(*(f.field)(&mut cfg), value(i), "{}", f.spec.name);
        }
        assert_eq!((cfg.x.kp, cfg.psi.kd, cfg.kff_a), (0.01, 0.12, 0.21));
    }

    fn any_f64() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            4 => -1e3f64..1e3,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(f64::MAX),
            1 => Just(-f64::MAX),
        ]
    }

    proptest::proptest! {
        #[test]
        fn garbage_gives_finite_commands_within_limits(
            v in proptest::collection::vec(any_f64(), 8 * 12),
            flags in proptest::collection::vec(proptest::bool::ANY, 2 * 12),
        ) {
            let cfg = ControlConfig::default();
            let mut c = ControlRoutine::new(&cfg).unwrap();
            for (k, w) in v.chunks(8).enumerate() {
                let p = Pose {
                    p_fixed: Vector3::new(w[0], w[1], w[2]),
                    psi: w[3],
                    valid: flags[2 * k],
                    ..Pose::default()
                };
                let s = sp(Vector3::new(w[4], w[5], w[6]), w[7]);
                let out = c.update(flags[2 * k + 1] || k % 3 != 0, Some(&p), Some(&s), DT);
                for x in [out.roll, out.pitch, out.yaw_rate, out.thrust] {
                    proptest::prop_assert!(x.is_finite());
                }
                proptest::prop_assert!(out.roll.abs() <= cfg.max_angle);
                proptest::prop_assert!(out.pitch.abs() <= cfg.max_angle);
                proptest::prop_assert!(out.yaw_rate.abs() <= cfg.max_yaw_rate);
                proptest::prop_assert!((cfg.thrust_min..=cfg.thrust_max).contains(&out.thrust));
            }
        }
    }

    /// Drives the block through `step` (ports, mode wiring).
    struct Harness {
        block: Box<dyn Block>,
        inputs: Vec<Box<dyn AnySlot>>,
        outputs: Vec<Box<dyn AnySlot>>,
        rng: ChaCha8Rng,
        k: u64,
    }

    impl Harness {
        fn new(params: &[(&str, &str)]) -> Self {
            let p = Params::resolve(SPEC.params, params).unwrap();
            let ctx = BuildContext {
                name: "ctl".into(),
                rate_hz: 22,
                base_hz: 6600,
            };
            Self {
                block: (SPEC.build)(&p, &ctx).unwrap(),
                inputs: SPEC.inputs.iter().map(|s| s.msg.new_slot()).collect(),
                outputs: SPEC.outputs.iter().map(|s| s.msg.new_slot()).collect(),
                rng: ChaCha8Rng::seed_from_u64(0),
                k: 0,
            }
        }

        fn set<T: dart_framework::Message>(&mut self, i: usize, v: T) {
            let s = self.inputs[i]
                .as_any_mut()
                .downcast_mut::<Slot<T>>()
                .unwrap();
            s.value = v;
            s.tick = Some(0);
        }

        fn step(&mut self, wire_mode: bool) -> AttitudeCommand {
            let ins: Vec<Option<&dyn AnySlot>> = self
                .inputs
                .iter()
                .enumerate()
                .map(|(i, s)| (i != 2 || wire_mode).then_some(&**s))
                .collect();
            let mut stop = None;
            let tick = self.k * 300;
            let mut ctx = Context::new(tick, self.k, 6600, 22, &mut self.rng, &mut stop);
            let mut io = Io::new(&SPEC, &ins, &mut self.outputs, None);
            self.block.step(&mut io, &mut ctx);
            assert_eq!(io.fault(), None);
            self.k += 1;
            let out = self.outputs[0]
                .as_any()
                .downcast_ref::<Slot<AttitudeCommand>>();
            out.unwrap().value
        }
    }

    #[test]
    fn mode_wiring() {
        assert_eq!(MsgType::of::<FlightMode>(), SPEC.inputs[2].msg);
        let mut h = Harness::new(&[("ki_x", "0"), ("kd_x", "0")]);
        h.set(0, pose(Vector3::zeros(), 0.0));
        h.set(1, sp(Vector3::new(0.5, 0.0, 0.0), 0.0));
        // unwired mode: autonomous
        assert_relative_eq!(h.step(false).roll, 0.15, epsilon = 1e-15);
        // wired but not yet published: not autonomous, neutral command
        assert_eq!(h.step(true), neutral(0.4));
        h.set(
            2,
            FlightMode {
                autonomous: true,
                mission: false,
            },
        );
        assert_relative_eq!(h.step(true).roll, 0.15, epsilon = 1e-15);
        h.set(2, FlightMode::default());
        assert_eq!(h.step(true), neutral(0.4));
    }

    /// Closed loop with a toy model per axis: horizontal double integrators driven by
    /// g·tilt (small angles) plus a constant wind, a vertical one driven by
    /// 3 g (thrust − true hover thrust) with a hover-thrust error, heading ψ' = −yaw_rate.
    fn fly(cfg: &ControlConfig, seconds: f64) -> (Vector3<f64>, f64, AttitudeCommand) {
        let g = 9.81;
        let hover_true = 0.45; // the parameter says 0.4
        let wind = Vector3::new(0.3, 0.0, -0.2); // m/s², fixed frame
        let mut c = ControlRoutine::new(cfg).unwrap();
        let mut p = Vector3::new(0.8, -0.5, 5.0);
        let mut v = Vector3::zeros();
        let mut psi: f64 = 0.6;
        let target = sp(Vector3::new(0.0, 0.0, 4.0), -0.3);
        let sub = 20;
        let h = DT / f64::from(sub);
        let mut cmd = AttitudeCommand::default();
        let steps = (seconds / DT) as u64;
        for _ in 0..steps {
            cmd = c.update(true, Some(&pose(p, psi)), Some(&target), DT);
            for _ in 0..sub {
                let q = q_fixed_body_level(psi);
                let mut a = ((q * Vector3::y()) * cmd.roll - (q * Vector3::x()) * cmd.pitch) * g;
                a.y = 3.0 * g * (cmd.thrust - hover_true);
                a += wind;
                v += a * h;
                p += v * h;
                psi = wrap_pi(psi - cmd.yaw_rate * h);
            }
        }
        (p - target.p_fixed, wrap_pi(target.psi - psi), cmd)
    }

    #[test]
    fn closed_loop_converges_without_steady_state_error() {
        let (e, e_psi, cmd) = fly(&ControlConfig::default(), 150.0);
        assert!(e.norm() < 1e-3, "position error {e:?}");
        assert!(e_psi.abs() < 1e-6, "heading error {e_psi}");
        // the integrals have learned the true hover thrust and the wind trim
        assert_relative_eq!(cmd.thrust, 0.45, epsilon = 1e-4);
        // without integral action the same loop keeps an offset
        let no_i = ControlConfig {
            x: PidGains {
                ki: 0.0,
                ..ControlConfig::default().x
            },
            y: PidGains {
                ki: 0.0,
                ..ControlConfig::default().y
            },
            z: PidGains {
                ki: 0.0,
                ..ControlConfig::default().z
            },
            ..ControlConfig::default()
        };
        let (e, _, _) = fly(&no_i, 150.0);
        // vertical offset = (0.45 − 0.4) / kp_y = 0.5 m below
        assert_relative_eq!(e.y, -0.5, epsilon = 1e-3);
        assert!(e.x.abs() > 0.05 && e.z.abs() > 0.03, "{e:?}");
    }
}
