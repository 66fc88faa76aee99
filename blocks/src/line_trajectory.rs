//! `line_trajectory`: the reference of the thesis's experiments (4.6, Fig. 4.16): "a
//! straight trajectory with triangular velocity profile", in the test of 4.6.3 with a
//! maximum speed of 0.1 m/s from hover towards the marker until 1.5 m from it, "at
//! that distance, the drone automatically returns to the autonomous hovering mode".
//!
//! # Profile
//!
//! A line from `start` to `end` (fixed frame: x horizontal, y altitude, z distance
//! from the marker), length d = |end − start|, direction u = (end − start)/d. The speed
//! rises linearly to `max_speed` v at the midpoint and falls linearly to zero at the end.
//! The area under the triangle is the distance, d = v T / 2, so
//!
//! ```text
//! T = 2 d / v,   h = T/2 = d / v,   a = v / h = 2 v / T = v² / d
//! s(τ) = v τ² / (2h)            ṡ(τ) = v τ / h         0 ≤ τ ≤ h
//! s(τ) = d − v (T − τ)² / (2h)  ṡ(τ) = v (T − τ) / h   h < τ < T
//! s(τ) = d                      ṡ = 0                  τ ≥ T
//! ```
//!
//! (at τ = h both pieces give s = v h / 2 = d / 2 and ṡ = v exactly). Output
//! Q̄ = start + u s(τ) with feed-forward velocity u ṡ(τ); for τ ≥ T exactly `end`.
//! s is a closed-form function of τ, and τ is derived from integer ticks:
//! τ = (ticks elapsed while running) / base_hz. No float time is accumulated.
//!
//! # Start, pause, end
//!
//! The line runs while (a) the release tick is at or after the tick of `start_time`
//! (seconds of logical time, converted once in `build` by `BuildContext::ticks`: the
//! nearest tick) and (b) the mission switch `mode.mission` is on, if
//! `mode` is wired (unwired: always on; wired but not yet published: off). Before it
//! runs the set-point is `start` at rest (autonomous hovering, 4.6). If the mission
//! switch goes off mid-line the reference freezes where it is (zero velocity, i.e.
//! hover on the line; 5.6.1: without a mission the drone hovers) and resumes from
//! there when it comes back on; the paused interval does not count. At the end it
//! hovers at `end` and `status.complete` is true; the block does not stop the run.
//!
//! # Ports
//!
//! * in `mode` ([`FlightMode`], optional);
//! * out `setpoint` ([`Setpoint`]): Q̄, feed-forward velocity, ψ_d = `psi`;
//! * out `status` ([`MissionStatus`]): `complete` once the end is reached, `waiting`
//!   while hovering before the start or paused; `target_index` 0, `target_id`
//!   u32::MAX (no gate), `crossed` 0.
//!
//! # Parameters
//!
//! `start`, `end` (m, fixed frame), `max_speed` (m/s, 0.1 in the thesis), `start_time`
//! (s), `psi` (rad, the constant desired heading). There is no input data to be
//! garbage: the parameters are range-checked and finite.

use dart_framework::block::BuildContext;
use dart_framework::msg::frames::wrap_pi;
use dart_framework::msg::{FlightMode, MissionStatus, Setpoint};
use dart_framework::param::ParamError;
use dart_framework::time::Tick;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::Vector3;

const MODE: In<FlightMode> = In::new(
    0,
    "mode",
    "flight modes: the line runs while mission is on (unwired: always)",
);
const SETPOINT: Out<Setpoint> = Out::new(
    0,
    "setpoint",
    "set-point with feed-forward velocity, fixed frame",
);
const STATUS: Out<MissionStatus> = Out::new(1, "status", "complete once the end is reached");

const POINT: ParamKind = ParamKind::Vec3 {
    min: -100.0,
    max: 100.0,
};

pub const SPEC: BlockSpec = BlockSpec {
    kind: "line_trajectory",
    doc: "Straight line from start to end with a triangular velocity profile peaking at \
          max_speed at the midpoint (4.6), from start_time while the mission switch is on; \
          then hovers at the end and reports complete.",
    inputs: &[MODE.spec()],
    outputs: &[SETPOINT.spec(), STATUS.spec()],
    params: &[
        ParamSpec::new("start", POINT, "m")
            .default("(0.0, 0.0, 4.0)")
            .doc("first point, fixed frame (x horizontal, y altitude, z distance)"),
        ParamSpec::new("end", POINT, "m")
            .default("(0.0, 0.0, 1.5)")
            .doc("last point, fixed frame"),
        ParamSpec::new(
            "max_speed",
            ParamKind::Float {
                min: 0.001,
                max: 10.0,
            },
            "m/s",
        )
        .default("0.1")
        .doc("peak speed, reached at the midpoint"),
        ParamSpec::new(
            "start_time",
            ParamKind::Float {
                min: 0.0,
                max: 1.0e6,
            },
            "s",
        )
        .default("0.0")
        .doc("logical time before which the reference hovers at start"),
        ParamSpec::new(
            "psi",
            ParamKind::Float {
                min: -std::f64::consts::PI,
                max: std::f64::consts::PI,
            },
            "rad",
        )
        .default("0.0")
        .doc("desired heading ψ_d^f (0 faces the marker)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 22,
    build,
    portable: true,
};

/// The triangular profile of a line of length `d` at peak speed `v_max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    pub d: f64,
    pub v_max: f64,
    /// h = T/2 = d / v_max, the time of the peak.
    pub half: f64,
}

impl Triangle {
    /// `d` ≥ 0, `v_max` > 0 (checked by the caller).
    pub fn new(d: f64, v_max: f64) -> Self {
        Self {
            d,
            v_max,
            half: d / v_max,
        }
    }

    /// T = 2 d / v_max.
    pub fn duration(&self) -> f64 {
        2.0 * self.half
    }

    /// Acceleration a = v_max² / d (0 for a zero-length line).
    pub fn accel(&self) -> f64 {
        if self.half > 0.0 {
            self.v_max / self.half
        } else {
            0.0
        }
    }

    /// (s, ṡ) at τ s after the start.
    pub fn at(&self, tau: f64) -> (f64, f64) {
        let total = self.duration();
        if tau >= total {
            (self.d, 0.0)
        } else if tau <= 0.0 {
            (0.0, 0.0)
        } else if tau <= self.half {
            (
                0.5 * self.v_max * tau * tau / self.half,
                self.v_max * tau / self.half,
            )
        } else {
            let r = total - tau;
            (
                self.d - 0.5 * self.v_max * r * r / self.half,
                self.v_max * r / self.half,
            )
        }
    }
}

/// The line-trajectory block.
pub struct LineTrajectory {
    start: Vector3<f64>,
    end: Vector3<f64>,
    unit: Vector3<f64>,
    psi: f64,
    profile: Triangle,
    /// The tick nearest to `start_time`.
    start_tick: Tick,
    /// Ticks elapsed while running.
    elapsed: Tick,
    /// Tick of the previous release if it was running.
    prev_running: Option<Tick>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let start_tick = ctx.ticks("start_time", p.f64("start_time")?)?;
    Ok(Box::new(LineTrajectory::new(
        p.vec3("start")?,
        p.vec3("end")?,
        p.f64("max_speed")?,
        start_tick,
        p.f64("psi")?,
    )))
}

impl LineTrajectory {
    /// A line from `start` to `end` at peak speed `max_speed` (> 0, finite; the
    /// parameter schema guarantees it), running from tick `start_tick`.
    pub fn new(
        start: Vector3<f64>,
        end: Vector3<f64>,
        max_speed: f64,
        start_tick: Tick,
        psi: f64,
    ) -> Self {
        let delta = end - start;
        let d = delta.norm();
        Self {
            start,
            end,
            unit: if d > 0.0 { delta / d } else { Vector3::zeros() },
            psi: wrap_pi(psi),
            profile: Triangle::new(d, max_speed),
            start_tick,
            elapsed: 0,
            prev_running: None,
        }
    }

    pub fn profile(&self) -> &Triangle {
        &self.profile
    }

    /// The set-point and status at `tau` s of running time.
    pub fn at(&self, tau: f64) -> (Setpoint, bool) {
        if tau >= self.profile.duration() {
            let sp = Setpoint {
                p_fixed: self.end,
                v_fixed: Vector3::zeros(),
                psi: self.psi,
            };
            return (sp, true);
        }
        let (s, sdot) = self.profile.at(tau);
        let sp = Setpoint {
            p_fixed: self.start + self.unit * s,
            v_fixed: self.unit * sdot,
            psi: self.psi,
        };
        (sp, false)
    }
}

impl Block for LineTrajectory {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let mission = if io.is_wired(MODE) {
            io.read(MODE).is_some_and(|m| m.mission)
        } else {
            true
        };
        let running = mission && ctx.tick >= self.start_tick;
        if running {
            if let Some(prev) = self.prev_running {
                self.elapsed += ctx.tick.saturating_sub(prev);
            }
            self.prev_running = Some(ctx.tick);
        } else {
            self.prev_running = None;
        }
        let tau = self.elapsed as f64 / ctx.base_hz as f64;
        let (mut sp, complete) = self.at(tau);
        if !running {
            sp.v_fixed = Vector3::zeros();
        }
        io.write(SETPOINT, sp);
        io.write(
            STATUS,
            MissionStatus {
                target_index: 0,
                target_id: u32::MAX,
                crossed: 0,
                waiting: !running && !complete,
                complete,
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::go_to_point::Trapezoid;
    use approx::assert_relative_eq;
    use dart_framework::msg::{AnySlot, Slot};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn triangle_numbers() {
        // the thesis's test: 4 m → 1.5 m at 0.1 m/s: d = 2.5 m, T = 50 s, a = 0.004 m/s²
        let p = Triangle::new(2.5, 0.1);
        assert_relative_eq!(p.duration(), 50.0, epsilon = 1e-12);
        assert_relative_eq!(p.accel(), 0.004, epsilon = 1e-15);
        assert_eq!(
            p.at(p.half).1,
            0.1,
            "peak speed exactly max_speed at the midpoint"
        );
        assert_relative_eq!(p.at(p.half).0, 1.25, epsilon = 1e-12);
        // s = a τ²/2 in the first half, d − a (T − τ)²/2 in the second
        let (s, v) = p.at(10.0);
        assert_relative_eq!(s, 0.5 * 0.004 * 100.0, epsilon = 1e-12);
        assert_relative_eq!(v, 0.04, epsilon = 1e-12);
        let (s, v) = p.at(40.0);
        assert_relative_eq!(s, 2.5 - 0.5 * 0.004 * 100.0, epsilon = 1e-12);
        assert_relative_eq!(v, 0.04, epsilon = 1e-12);
        assert_eq!(p.at(50.0), (2.5, 0.0));
        assert_eq!(p.at(1e9), (2.5, 0.0));
    }

    #[test]
    fn triangle_is_continuous_at_the_peak_and_matches_the_trapezoid() {
        for (d, v) in [(2.5, 0.1), (1.0, 3.0), (7.3, 0.45)] {
            let p = Triangle::new(d, v);
            let h = p.half;
            let (l, r) = (p.at(h * (1.0 - 1e-12)), p.at(h * (1.0 + 1e-12)));
            assert!((l.0 - r.0).abs() < 1e-9 && (l.1 - r.1).abs() < 1e-9);
            assert!((p.at(h).0 - d / 2.0).abs() < 1e-12 * d);
            // goToPoint's trapezoid with a = v²/d has no cruise phase and agrees
            let t = Trapezoid::new(d, v, v * v / d);
            assert!(t.t_cruise.abs() < 1e-9);
            for k in 0..=100 {
                let tau = p.duration() * f64::from(k) / 100.0;
                let (a, b) = (p.at(tau), t.at(tau));
                assert!(
                    (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9,
                    "{tau}"
                );
            }
        }
    }

    struct Harness {
        block: Box<dyn Block>,
        mode: Box<dyn AnySlot>,
        outputs: Vec<Box<dyn AnySlot>>,
        rng: ChaCha8Rng,
        k: u64,
    }

    const BASE: u64 = 6600;
    const PERIOD: u64 = 300; // 22 Hz

    impl Harness {
        fn new(params: &[(&str, &str)]) -> Self {
            let p = Params::resolve(SPEC.params, params).unwrap();
            let ctx = BuildContext {
                name: "line".into(),
                rate_hz: 22,
                base_hz: BASE,
            };
            Self {
                block: (SPEC.build)(&p, &ctx).unwrap(),
                mode: SPEC.inputs[0].msg.new_slot(),
                outputs: SPEC.outputs.iter().map(|s| s.msg.new_slot()).collect(),
                rng: ChaCha8Rng::seed_from_u64(0),
                k: 0,
            }
        }

        fn set_mission(&mut self, on: bool) {
            let s = self
                .mode
                .as_any_mut()
                .downcast_mut::<Slot<FlightMode>>()
                .unwrap();
            s.value = FlightMode {
                autonomous: true,
                mission: on,
            };
            s.tick = Some(0);
        }

        fn step(&mut self, wired: bool) -> (Setpoint, MissionStatus) {
            let ins: [Option<&dyn AnySlot>; 1] = [wired.then_some(&*self.mode)];
            let mut stop = None;
            let mut ctx = Context::new(self.k * PERIOD, self.k, BASE, 22, &mut self.rng, &mut stop);
            let mut io = Io::new(&SPEC, &ins, &mut self.outputs, None);
            self.block.step(&mut io, &mut ctx);
            assert_eq!(io.fault(), None);
            assert!(stop.is_none(), "the line never stops the run");
            self.k += 1;
            let sp = self.outputs[0]
                .as_any()
                .downcast_ref::<Slot<Setpoint>>()
                .unwrap();
            let st = self.outputs[1]
                .as_any()
                .downcast_ref::<Slot<MissionStatus>>()
                .unwrap();
            (sp.value, st.value)
        }
    }

    #[test]
    fn hovers_before_start_time_then_runs_to_the_end() {
        // 1 m along +x at 0.5 m/s: T = 4 s = 88 releases; start at 1 s (release 22)
        let mut h = Harness::new(&[
            ("start", "(0, 1, 2)"),
            ("end", "(1, 1, 2)"),
            ("max_speed", "0.5"),
            ("start_time", "1.0"),
            ("psi", "0.25"),
        ]);
        for _ in 0..22 {
            let (sp, st) = h.step(false);
            assert_eq!(sp.p_fixed, Vector3::new(0.0, 1.0, 2.0));
            assert_eq!(sp.v_fixed, Vector3::zeros());
            assert_eq!(sp.psi, 0.25);
            assert!(st.waiting && !st.complete);
        }
        // release 22 is τ = 0; release 22 + 44 (τ = 2 s) is the midpoint
        let mut peak = 0.0f64;
        for j in 0..88 {
            let (sp, st) = h.step(false);
            let tau = f64::from(j) / 22.0;
            let expect = Triangle::new(1.0, 0.5).at(tau);
            assert_relative_eq!(sp.p_fixed.x, expect.0, epsilon = 1e-12);
            assert_relative_eq!(sp.v_fixed.x, expect.1, epsilon = 1e-12);
            assert_eq!((sp.p_fixed.y, sp.p_fixed.z), (1.0, 2.0));
            assert!(!st.waiting && !st.complete);
            peak = peak.max(sp.v_fixed.x);
        }
        assert_relative_eq!(peak, 0.5, epsilon = 1e-12);
        for _ in 0..10 {
            let (sp, st) = h.step(false);
            assert_eq!(sp.p_fixed, Vector3::new(1.0, 1.0, 2.0));
            assert_eq!(sp.v_fixed, Vector3::zeros());
            assert!(st.complete && !st.waiting);
        }
    }

    #[test]
    fn mission_switch_starts_and_pauses() {
        let mut h = Harness::new(&[
            ("start", "(0, 0, 4)"),
            ("end", "(0, 0, 2)"),
            ("max_speed", "1.0"),
        ]);
        // wired, nothing published: hover at start
        assert_eq!(h.step(true).0.p_fixed, Vector3::new(0.0, 0.0, 4.0));
        h.set_mission(false);
        assert!(h.step(true).1.waiting);
        h.set_mission(true);
        let p = Triangle::new(2.0, 1.0);
        for j in 0..11 {
            let (sp, _) = h.step(true);
            assert_relative_eq!(
                sp.p_fixed.z,
                4.0 - p.at(f64::from(j) / 22.0).0,
                epsilon = 1e-12
            );
        }
        // pause: the reference freezes at τ = 10/22 with zero velocity
        h.set_mission(false);
        let frozen = 4.0 - p.at(10.0 / 22.0).0;
        for _ in 0..30 {
            let (sp, st) = h.step(true);
            assert_relative_eq!(sp.p_fixed.z, frozen, epsilon = 1e-12);
            assert_eq!(sp.v_fixed, Vector3::zeros());
            assert!(st.waiting);
        }
        // resume: continues from τ = 10/22, the pause does not count
        h.set_mission(true);
        for j in 10..20 {
            let (sp, _) = h.step(true);
            assert_relative_eq!(
                sp.p_fixed.z,
                4.0 - p.at(f64::from(j) / 22.0).0,
                epsilon = 1e-12
            );
            assert!(sp.v_fixed.z < 0.0);
        }
    }

    #[test]
    fn zero_length_line_is_complete_at_once() {
        let mut h = Harness::new(&[("start", "(1, 2, 3)"), ("end", "(1, 2, 3)")]);
        let (sp, st) = h.step(false);
        assert!(st.complete);
        assert_eq!(sp.p_fixed, Vector3::new(1.0, 2.0, 3.0));
    }
}
