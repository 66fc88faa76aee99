//! `goToPoint` (5.6.1): the reference generator the mission supervisor calls once it
//! has the endpoints of the current gate ("a call to the `goToPoint()` function, which
//! has the task of generating the reference trajectories"). Not a block: a plain value
//! built from two endpoints, evaluated as a pure function of the time elapsed since the
//! supervisor started the segment (so nothing is integrated and no float time is
//! accumulated; the caller derives the elapsed time from ticks).
//!
//! # Path and profile
//!
//! A straight line from `from` to `to` (fixed frame: x horizontal, y altitude,
//! z distance from the marker), d = |to − from|, unit direction u = (to − from)/d, with
//! a trapezoidal speed profile: constant acceleration `accel` up to the cruise `speed`
//! v, cruise, constant deceleration to rest at `to`. The thesis gives no profile for
//! goToPoint; chapter 4's experiments use a triangular one (4.6), which is the special
//! case where the cruise phase vanishes: when d < v²/a the peak speed is
//! v_p = √(a d) < v and the profile is triangular. With t_a = v_p / a,
//! d_a = a t_a² / 2, t_c = (d − 2 d_a) / v_p, T = 2 t_a + t_c:
//!
//! ```text
//! s(t) = a t²/2                    ṡ = a t          0 ≤ t < t_a
//!      = d_a + v_p (t − t_a)       ṡ = v_p          t_a ≤ t < t_a + t_c
//!      = d − a (T − t)²/2          ṡ = a (T − t)    t_a + t_c ≤ t < T
//!      = d                         ṡ = 0            t ≥ T (exactly `to`)
//! ```
//!
//! Q̄(t) = from + u s(t), feed-forward velocity u ṡ(t); before t = 0 the reference is
//! `from` at rest.
//!
//! # Heading
//!
//! The heading turns from `psi_from` to `psi_to` the short way (Δψ = wrap(ψ_to − ψ_from)),
//! following the same normalised progress: ψ(t) = wrap(ψ_from + Δψ s(t)/d), so the
//! drone arrives with the gate's heading ψ_d^f of (5.4) and turns smoothly. A segment
//! of zero length (a pure heading change) gives ψ_to at once; the controller's
//! yaw-rate limit then sets the turning rate.
//!
//! # Turn, then line: the supervisor's segment
//!
//! The mission supervisor ([`crate::supervisor`]) flies each segment with
//! [`straight_line`]: first a turn in place from its current heading to the gate's ψ_d
//! (the short way, with the same trapezoidal profile at `yaw_rate` and `yaw_accel`),
//! then a [`GoToPoint`] line at constant heading ψ_d, then hold at the end point.
//! Turning before moving keeps the camera on the gate and the heading at ψ_d along
//! E1 → E2 (the crossing); E1 → E2 has no turn. Like [`GoToPoint::at`] it is a pure
//! function of the seconds elapsed since the segment started ([`Motion`] holds the
//! limits, [`Reference`] is the result).

use dart_framework::msg::Setpoint;
use dart_framework::msg::frames::wrap_pi;
use nalgebra::Vector3;

/// Why a [`GoToPoint`] could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GoToPointError {
    #[error("endpoints and headings must be finite")]
    NonFinite,
    #[error("speed must be finite and > 0")]
    BadSpeed,
    #[error("acceleration must be finite and > 0")]
    BadAccel,
}

/// A speed profile along a path of length `d`: trapezoidal, or triangular when the
/// cruise speed cannot be reached. Pure function of time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trapezoid {
    pub d: f64,
    pub accel: f64,
    /// Peak speed v_p (the cruise speed, or √(a d) when triangular).
    pub v_peak: f64,
    /// Acceleration (and deceleration) time t_a.
    pub t_acc: f64,
    /// Cruise time t_c.
    pub t_cruise: f64,
}

impl Trapezoid {
    /// Profile for distance `d` ≥ 0, cruise speed `speed` > 0, acceleration `accel` > 0.
    pub fn new(d: f64, speed: f64, accel: f64) -> Self {
        if d * accel >= speed * speed {
            let t_acc = speed / accel;
            let d_acc = 0.5 * accel * t_acc * t_acc;
            Self {
                d,
                accel,
                v_peak: speed,
                t_acc,
                t_cruise: (d - 2.0 * d_acc) / speed,
            }
        } else {
            let v_peak = (accel * d).sqrt();
            Self {
                d,
                accel,
                v_peak,
                t_acc: v_peak / accel,
                t_cruise: 0.0,
            }
        }
    }

    /// Total duration T.
    pub fn duration(&self) -> f64 {
        2.0 * self.t_acc + self.t_cruise
    }

    /// (s, ṡ) at time `t` since the start.
    pub fn at(&self, t: f64) -> (f64, f64) {
        let total = self.duration();
        if t >= total {
            (self.d, 0.0)
        } else if t <= 0.0 {
            (0.0, 0.0)
        } else if t < self.t_acc {
            (0.5 * self.accel * t * t, self.accel * t)
        } else if t < self.t_acc + self.t_cruise {
            let d_acc = 0.5 * self.accel * self.t_acc * self.t_acc;
            (d_acc + self.v_peak * (t - self.t_acc), self.v_peak)
        } else {
            let r = total - t;
            (self.d - 0.5 * self.accel * r * r, self.accel * r)
        }
    }
}

/// One straight segment of the supervisor's reference (goToPoint of 5.6.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoToPoint {
    from: Vector3<f64>,
    to: Vector3<f64>,
    /// Unit direction u (zero for a zero-length segment).
    unit: Vector3<f64>,
    psi_from: f64,
    psi_to: f64,
    dpsi: f64,
    profile: Trapezoid,
}

/// The reference at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoToPointSample {
    pub setpoint: Setpoint,
    /// The end has been reached (t ≥ T).
    pub complete: bool,
}

impl GoToPoint {
    /// A segment from `from` (heading `psi_from`) to `to` (heading `psi_to`), fixed frame,
    /// at cruise speed `speed` m/s with acceleration `accel` m/s².
    pub fn new(
        from: Vector3<f64>,
        psi_from: f64,
        to: Vector3<f64>,
        psi_to: f64,
        speed: f64,
        accel: f64,
    ) -> Result<Self, GoToPointError> {
        let finite = from.iter().chain(to.iter()).all(|v| v.is_finite())
            && psi_from.is_finite()
            && psi_to.is_finite();
        if !finite {
            return Err(GoToPointError::NonFinite);
        }
        if !(speed.is_finite() && speed > 0.0) {
            return Err(GoToPointError::BadSpeed);
        }
        if !(accel.is_finite() && accel > 0.0) {
            return Err(GoToPointError::BadAccel);
        }
        let delta = to - from;
        let d = delta.norm();
        let unit = if d > 0.0 { delta / d } else { Vector3::zeros() };
        Ok(Self {
            from,
            to,
            unit,
            psi_from: wrap_pi(psi_from),
            psi_to: wrap_pi(psi_to),
            dpsi: wrap_pi(psi_to - psi_from),
            profile: Trapezoid::new(d, speed, accel),
        })
    }

    /// The speed profile.
    pub fn profile(&self) -> &Trapezoid {
        &self.profile
    }

    /// Duration T of the segment, s.
    pub fn duration(&self) -> f64 {
        self.profile.duration()
    }

    /// The reference `elapsed` seconds after the start of the segment.
    pub fn at(&self, elapsed: f64) -> GoToPointSample {
        let p = &self.profile;
        if elapsed >= p.duration() {
            return GoToPointSample {
                setpoint: Setpoint {
                    p_fixed: self.to,
                    v_fixed: Vector3::zeros(),
                    psi: self.psi_to,
                },
                complete: true,
            };
        }
        let (s, sdot) = p.at(elapsed);
        // p.d > 0 here: a zero-length segment has T = 0 and returned above
        let sigma = s / p.d;
        GoToPointSample {
            setpoint: Setpoint {
                p_fixed: self.from + self.unit * s,
                v_fixed: self.unit * sdot,
                psi: wrap_pi(self.psi_from + self.dpsi * sigma),
            },
            complete: false,
        }
    }
}

/// The reference of a straight segment at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// Position, m, fixed frame.
    pub p: Vector3<f64>,
    /// Feed-forward velocity, m/s, fixed frame.
    pub v: Vector3<f64>,
    /// Heading, rad, in (−π, π].
    pub psi: f64,
    /// The end point and heading are reached.
    pub done: bool,
}

/// Speed and acceleration limits of one straight segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Cruise speed, m/s (> 0).
    pub speed: f64,
    /// Acceleration and deceleration, m/s² (> 0).
    pub accel: f64,
    /// Turn rate, rad/s (> 0).
    pub yaw_rate: f64,
    /// Angular acceleration of the turn, rad/s² (> 0).
    pub yaw_accel: f64,
}

/// goToPoint (5.6.1): turn in place from `psi0` to `psi1` (shortest way), then go from
/// `p0` to `p1` in a straight line, then hold; evaluated `elapsed_s` seconds after the
/// segment started. Both the turn and the line follow the trapezoidal speed profile of
/// [`GoToPoint`] (cruise rate, acceleration), so the reference has no velocity
/// steps that the controller could not follow.
pub fn straight_line(
    p0: &Vector3<f64>,
    p1: &Vector3<f64>,
    psi0: f64,
    psi1: f64,
    m: &Motion,
    elapsed_s: f64,
) -> Reference {
    let dpsi = wrap_pi(psi1 - psi0);
    let turn = Trapezoid::new(dpsi.abs(), m.yaw_rate, m.yaw_accel);
    if elapsed_s < turn.duration() {
        let (a, _) = turn.at(elapsed_s);
        return Reference {
            p: *p0,
            v: Vector3::zeros(),
            psi: wrap_pi(psi0 + dpsi.signum() * a),
            done: false,
        };
    }
    let psi = wrap_pi(psi1);
    let sample = GoToPoint::new(*p0, psi, *p1, psi, m.speed, m.accel)
        .map(|g| g.at(elapsed_s - turn.duration()));
    match sample {
        Ok(s) => Reference {
            p: s.setpoint.p_fixed,
            v: s.setpoint.v_fixed,
            psi,
            done: s.complete,
        },
        // non-finite end points: hold the start
        Err(_) => Reference {
            p: *p0,
            v: Vector3::zeros(),
            psi: wrap_pi(psi0),
            done: true,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn trapezoid_numbers() {
        // d = 3 m, v = 1 m/s, a = 0.5 m/s²: t_a = 2 s, d_a = 1 m, t_c = 1 s, T = 5 s
        let p = Trapezoid::new(3.0, 1.0, 0.5);
        assert_relative_eq!(p.t_acc, 2.0);
        assert_relative_eq!(p.t_cruise, 1.0);
        assert_relative_eq!(p.duration(), 5.0);
        assert_eq!(p.at(1.0), (0.25, 0.5));
        assert_eq!(p.at(2.0), (1.0, 1.0));
        assert_eq!(p.at(2.5), (1.5, 1.0));
        assert_eq!(p.at(4.0), (2.75, 0.5));
        assert_eq!(p.at(5.0), (3.0, 0.0));
        assert_eq!(p.at(-1.0), (0.0, 0.0));
    }

    #[test]
    fn short_segment_is_triangular() {
        // d = 0.5 m < v²/a = 2 m: v_p = √(0.5·0.5) = 0.5 m/s, t_a = 1 s, T = 2 s
        let p = Trapezoid::new(0.5, 1.0, 0.5);
        assert_relative_eq!(p.v_peak, 0.5, epsilon = 1e-15);
        assert_eq!(p.t_cruise, 0.0);
        assert_relative_eq!(p.duration(), 2.0, epsilon = 1e-15);
        let (s, sd) = p.at(1.0);
        assert_relative_eq!(s, 0.25, epsilon = 1e-15);
        assert_relative_eq!(sd, 0.5, epsilon = 1e-15);
    }

    #[test]
    fn profile_is_continuous_and_its_speed_is_the_derivative() {
        for (d, sp, a) in [(3.0, 1.0, 0.5), (0.5, 1.0, 0.5), (10.0, 0.1, 0.02)] {
            let p = Trapezoid::new(d, sp, a);
            let n = 4000;
            let dt = p.duration() / f64::from(n);
            let mut prev = p.at(0.0);
            let mut max_v: f64 = 0.0;
            for k in 1..=n {
                let t = dt * f64::from(k);
                let cur = p.at(t);
                // the secant slope matches ṡ at the midpoint (exact on each quadratic
                // piece, within a·dt where the piece changes)
                let mid = p.at(t - 0.5 * dt).1;
                assert!(((cur.0 - prev.0) / dt - mid).abs() <= a * dt);
                assert!(cur.0 >= prev.0 - 1e-15, "monotone");
                assert!((cur.0 - prev.0).abs() <= sp * dt + 1e-12, "continuous");
                max_v = max_v.max(cur.1);
                prev = cur;
            }
            assert_eq!(prev, (d, 0.0));
            assert!(max_v <= sp + 1e-12);
        }
    }

    #[test]
    fn segment_moves_along_the_line_with_heading() {
        let g = GoToPoint::new(v(0.0, 1.0, 4.0), 0.0, v(3.0, 1.0, 0.0), 1.0, 1.0, 0.5).unwrap();
        // d = 5 m: t_a = 2 s, t_c = 3 s, T = 7 s
        assert_relative_eq!(g.duration(), 7.0, epsilon = 1e-12);
        let s = g.at(2.0);
        assert!(!s.complete);
        // 1 m along u = (0.6, 0, −0.8)
        assert!((s.setpoint.p_fixed - v(0.6, 1.0, 3.2)).norm() < 1e-12);
        assert!((s.setpoint.v_fixed - v(0.6, 0.0, -0.8)).norm() < 1e-12);
        assert_relative_eq!(s.setpoint.psi, 0.2, epsilon = 1e-12);
        let e = g.at(7.0);
        assert!(e.complete);
        assert_eq!(e.setpoint.p_fixed, v(3.0, 1.0, 0.0));
        assert_eq!(e.setpoint.v_fixed, Vector3::zeros());
        assert_eq!(e.setpoint.psi, 1.0);
        let b = g.at(-3.0);
        assert_eq!(b.setpoint.p_fixed, v(0.0, 1.0, 4.0));
        assert_eq!(b.setpoint.psi, 0.0);
    }

    #[test]
    fn heading_turns_the_short_way() {
        // from 3.0 to −2.8: +0.483 rad across π, not −5.8 rad
        let g = GoToPoint::new(v(0.0, 0.0, 0.0), 3.0, v(1.0, 0.0, 0.0), -2.8, 1.0, 1.0).unwrap();
        let half = g.at(0.5 * g.duration()).setpoint.psi;
        let expect = 3.0 + 0.5 * (2.0 * std::f64::consts::PI - 5.8) - 2.0 * std::f64::consts::PI;
        assert_relative_eq!(half, expect, epsilon = 1e-12);
        assert!(half < -3.0);
    }

    #[test]
    fn zero_length_segment_turns_at_once() {
        let g = GoToPoint::new(v(1.0, 2.0, 3.0), 0.0, v(1.0, 2.0, 3.0), 0.5, 1.0, 1.0).unwrap();
        assert_eq!(g.duration(), 0.0);
        let s = g.at(0.0);
        assert!(s.complete);
        assert_eq!(s.setpoint.psi, 0.5);
        assert_eq!(s.setpoint.p_fixed, v(1.0, 2.0, 3.0));
    }

    #[test]
    fn garbage_is_rejected() {
        let o = Vector3::zeros();
        let x = Vector3::x();
        assert_eq!(
            GoToPoint::new(v(f64::NAN, 0.0, 0.0), 0.0, x, 0.0, 1.0, 1.0),
            Err(GoToPointError::NonFinite)
        );
        assert_eq!(
            GoToPoint::new(o, f64::INFINITY, x, 0.0, 1.0, 1.0),
            Err(GoToPointError::NonFinite)
        );
        assert_eq!(
            GoToPoint::new(o, 0.0, x, 0.0, 0.0, 1.0),
            Err(GoToPointError::BadSpeed)
        );
        assert_eq!(
            GoToPoint::new(o, 0.0, x, 0.0, 1.0, -1.0),
            Err(GoToPointError::BadAccel)
        );
        assert_eq!(
            GoToPoint::new(o, 0.0, x, 0.0, 1.0, f64::NAN),
            Err(GoToPointError::BadAccel)
        );
    }

    #[test]
    fn straight_line_profile() {
        let p0 = Vector3::new(0.0, 1.0, 0.0);
        let p1 = Vector3::new(3.0, 1.0, -4.0); // 5 m
        let m = Motion {
            speed: 1.0,
            accel: 1.0,
            yaw_rate: 0.5,
            yaw_accel: 1.0,
        };
        // turn 1 rad: 0.5 s accelerating to 0.5 rad/s (0.125 rad), 1.5 s cruise, 0.5 s
        // braking: 2.5 s in place; at 1 s the heading is 0.125 + 0.5 * 0.5 = 0.375
        let r = straight_line(&p0, &p1, 0.0, 1.0, &m, 1.0);
        assert_eq!(r.p, p0);
        assert!((r.psi - 0.375).abs() < 1e-15 && !r.done, "{}", r.psi);
        // then 5 m: 1 s to 1 m/s (0.5 m), 4 s cruise, 1 s braking; at 4.5 s (2 s into
        // the line) s = 0.5 + 1.0 = 1.5 m along (0.6, 0, -0.8)
        let r = straight_line(&p0, &p1, 0.0, 1.0, &m, 4.5);
        assert!(
            close(&r.p, &Vector3::new(0.9, 1.0, -1.2), 1e-12),
            "{:?}",
            r.p
        );
        assert!(close(&r.v, &Vector3::new(0.6, 0.0, -0.8), 1e-12));
        assert_eq!(r.psi, 1.0);
        // braking: 0.5 s before the end (2.5 + 6 s) s = 5 - 0.5 * 0.25
        let r = straight_line(&p0, &p1, 0.0, 1.0, &m, 8.0);
        assert!(
            close(&r.p, &(p0 + Vector3::new(0.6, 0.0, -0.8) * 4.875), 1e-12) && !r.done,
            "{r:?}"
        );
        assert!(close(&r.v, &Vector3::new(0.3, 0.0, -0.4), 1e-12));
        let r = straight_line(&p0, &p1, 0.0, 1.0, &m, 8.5);
        assert!(r.done && r.p == p1 && r.v == Vector3::zeros());
        // shortest turn across ±π
        let r = straight_line(&p0, &p0, 3.0, -3.0, &m, 1.0);
        assert!(wrap_pi(r.psi - 3.0) > 0.0 && !r.done, "{}", r.psi);
        // zero-length segment without turn is done at once
        assert!(straight_line(&p0, &p0, 0.2, 0.2, &m, 0.0).done);
    }
}
