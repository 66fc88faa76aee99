//! The gate mission's supervisor (thesis 5.6.1, Fig. 5.7) as a pure state machine: it
//! walks the desired sequence of gate ids over the mission map
//! ([`crate::update_map`]) and generates the set-point, straight lines through each
//! gate's endpoints E1 → E2 (5.5, [`crate::gate_endpoints`]), hovering while the next
//! gate is unknown. Not a block: the `planner_core` block
//! ([`crate::planner_core`]) feeds it the map, the measured body position and the
//! mission switch, and publishes what it returns. No I/O, no clock: every result is a
//! function of the ticks it is given.
//!
//! # Frames
//! Set-points and the map are in the fixed frame (x horizontal, y altitude up, z from
//! the origin marker towards the drone; heading ψ about +y_fixed, 0 facing −z_fixed).
//!
//! # Phases ([`Phase`])
//! * `Off`: mission off. The set-point glides (turn first, then a straight line at
//!   `speed`) from wherever it is to the `hover` point and `hover_psi`; at start it *is*
//!   the hover point ("a fixed endpoint").
//! * `Waiting`: mission on, current gate not in the map (searchGateInMap false): hover
//!   where the set-point is (zero velocity), `status.waiting = true` (5.6.1: "if the
//!   next gate is unknown the supervisor hovers").
//! * `Approach`: fly to E1 of the current gate (updateEndpoint + goToPoint).
//! * `Cross`: fly E1 → E2.
//! * `Complete`: past the last gate, hover at its E2, `status.complete = true`;
//!   [`Supervisor::complete_tick`] is the tick it got there.
//!
//! Switching from one point to the next is *reached*: the reference has arrived at the
//! point **and** the measured body is within `cross_radius` of it. Crossing a gate is
//! therefore reaching E2 (which lies past the gate plane for O2 = (0, 0, −d)); without a
//! measured body (an invalid pose) the supervisor never advances: it holds, or finishes
//! its current straight segment, which never leaves the planned path. Mission switched
//! off: `Off` (glide to the hover point); on again: resume at the current gate from
//! where the set-point is.
//!
//! When the map entry of the current gate is replaced (moved ≥ η, 5.15, a new
//! `revision`) during `Approach`/`Cross`, the segment is recomputed from the current
//! set-point to the new E1/E2 (same phase, no jump). At most [`MAX_TRANSITIONS`] phase
//! changes happen in one release (Cross → Waiting → Approach is two).
//!
//! # The reference
//! Each segment is [`straight_line`] (turn in place to the gate's ψ_d, then the line,
//! then hold) evaluated at the seconds elapsed since the segment started, derived from
//! ticks: `(tick − start) / base_hz`, never accumulated. Every change of target starts
//! the new segment at the current reference, so the set-point never jumps.

use crate::go_to_point::{Motion, Reference, straight_line};
use crate::update_map::MissionMap;
use dart_framework::Tick;
use dart_framework::msg::{GateTarget, MissionStatus, Phase};
use nalgebra::Vector3;

/// At most this many phase changes per release (Cross → Waiting → Approach is 2).
pub const MAX_TRANSITIONS: usize = 4;

/// What the supervisor is told once.
#[derive(Clone, Debug, PartialEq)]
pub struct SupervisorConfig {
    /// Gate ids to cross, in order (repeats allowed).
    pub sequence: Vec<u32>,
    /// Speeds and accelerations of the segments.
    pub motion: Motion,
    /// Hover point while the mission is off, m, fixed frame.
    pub hover: Vector3<f64>,
    /// Heading while the mission is off, rad.
    pub hover_psi: f64,
    /// A point is reached when the reference is there and the body within this, m.
    pub cross_radius: f64,
    /// Ticks per second (the graph's base rate).
    pub base_hz: u64,
}

/// One straight segment: from the reference where it started to a point and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    psi0: f64,
    psi1: f64,
    start: Tick,
}

impl Segment {
    /// Stay at `p` with heading `psi`.
    fn hold(p: Vector3<f64>, psi: f64, start: Tick) -> Self {
        Self {
            p0: p,
            p1: p,
            psi0: psi,
            psi1: psi,
            start,
        }
    }

    /// From the reference `r` to `p1`, `psi1`.
    fn from(r: &Reference, p1: Vector3<f64>, psi1: f64, start: Tick) -> Self {
        Self {
            p0: r.p,
            p1,
            psi0: r.psi,
            psi1,
            start,
        }
    }
}

/// The supervisor's state.
#[derive(Clone, Debug)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    phase: Phase,
    /// Position in `sequence` of the current gate.
    index: usize,
    crossed: u32,
    seg: Segment,
    /// Map revision of the current gate when its segment started.
    seg_revision: u32,
    complete_tick: Option<Tick>,
}

impl Supervisor {
    /// Off, at the hover point.
    pub fn new(cfg: SupervisorConfig) -> Self {
        let seg = Segment::hold(cfg.hover, cfg.hover_psi, 0);
        Self {
            cfg,
            phase: Phase::Off,
            index: 0,
            crossed: 0,
            seg,
            seg_revision: 0,
            complete_tick: None,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The gate sequence.
    pub fn sequence(&self) -> &[u32] {
        &self.cfg.sequence
    }

    /// The id of the current gate (`None` once past the last one).
    pub fn current_gate(&self) -> Option<u32> {
        self.cfg.sequence.get(self.index).copied()
    }

    /// The tick at which the mission first became complete.
    pub fn complete_tick(&self) -> Option<Tick> {
        self.complete_tick
    }

    /// The set-point at `tick`.
    pub fn reference(&self, tick: Tick) -> Reference {
        let elapsed = tick.saturating_sub(self.seg.start) as f64 / self.cfg.base_hz.max(1) as f64;
        let s = &self.seg;
        straight_line(&s.p0, &s.p1, s.psi0, s.psi1, &self.cfg.motion, elapsed)
    }

    fn reached(&self, r: &Reference, body: Option<&Vector3<f64>>, point: &Vector3<f64>) -> bool {
        r.done && body.is_some_and(|b| (b - point).norm() <= self.cfg.cross_radius)
    }

    /// One release at `tick` (Fig. 5.7): `on` is the mission switch, `map` the mission
    /// map after this release's detections, `body` the measured position (`None`
    /// without a valid pose).
    pub fn advance(&mut self, tick: Tick, on: bool, map: &MissionMap, body: Option<&Vector3<f64>>) {
        if !on {
            if self.phase != Phase::Off {
                let r = self.reference(tick);
                self.phase = Phase::Off;
                self.seg = Segment::from(&r, self.cfg.hover, self.cfg.hover_psi, tick);
            }
            return;
        }
        for _ in 0..MAX_TRANSITIONS {
            let r = self.reference(tick);
            let target = self.current_gate();
            // searchGateInMap + getElementByMap
            let entry = target.and_then(|id| map.get(id)).copied();
            match (self.phase, entry) {
                (Phase::Off, _) => {
                    self.phase = if target.is_some() {
                        Phase::Waiting
                    } else {
                        Phase::Complete
                    };
                    self.seg = Segment::hold(r.p, r.psi, tick);
                }
                (Phase::Waiting, Some(e)) => {
                    // updateEndpoint + goToPoint(E1)
                    self.phase = Phase::Approach;
                    self.seg_revision = e.revision;
                    self.seg = Segment::from(&r, e.gate.e1_fixed, e.gate.psi_d, tick);
                }
                (Phase::Approach, Some(e)) if e.revision != self.seg_revision => {
                    self.seg_revision = e.revision;
                    self.seg = Segment::from(&r, e.gate.e1_fixed, e.gate.psi_d, tick);
                    break;
                }
                (Phase::Approach, Some(e)) if self.reached(&r, body, &e.gate.e1_fixed) => {
                    self.phase = Phase::Cross;
                    self.seg = Segment::from(&r, e.gate.e2_fixed, e.gate.psi_d, tick);
                }
                (Phase::Cross, Some(e)) if e.revision != self.seg_revision => {
                    self.seg_revision = e.revision;
                    self.seg = Segment::from(&r, e.gate.e2_fixed, e.gate.psi_d, tick);
                    break;
                }
                (Phase::Cross, Some(e)) if self.reached(&r, body, &e.gate.e2_fixed) => {
                    self.crossed += 1;
                    self.index += 1;
                    self.seg = Segment::hold(r.p, r.psi, tick);
                    if self.index >= self.cfg.sequence.len() {
                        self.phase = Phase::Complete;
                        self.complete_tick.get_or_insert(tick);
                    } else {
                        self.phase = Phase::Waiting;
                    }
                }
                _ => break,
            }
        }
    }

    /// Mission progress (out `status`).
    pub fn status(&self) -> MissionStatus {
        let n = self.cfg.sequence.len();
        MissionStatus {
            target_index: self.index.min(n) as u32,
            target_id: self.current_gate().unwrap_or(u32::MAX),
            crossed: self.crossed,
            waiting: self.phase == Phase::Waiting,
            complete: self.index >= n,
        }
    }

    /// The current gate and its map entry (out `target`, the display overlay of
    /// Fig. 5.8).
    pub fn target(&self, map: &MissionMap) -> GateTarget {
        let id = self.current_gate();
        let entry = id.and_then(|id| map.get(id));
        let mut t = GateTarget {
            gate_id: id.unwrap_or(u32::MAX),
            known: entry.is_some(),
            phase: self.phase.code(),
            ..GateTarget::default()
        };
        if let Some(e) = entry {
            t.e1_fixed = e.gate.e1_fixed;
            t.e2_fixed = e.gate.e2_fixed;
            t.psi_d = e.gate.psi_d;
            t.p_gate_fixed = e.gate.p_gate_fixed;
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gate_endpoints::GateEndpoints;
    use crate::update_map::Norm;

    const BASE: u64 = 100;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// A gate at `p` crossed along −z_fixed (ψ_d = 0), E1 1 m before, E2 1 m behind.
    fn gate(p: Vector3<f64>) -> GateEndpoints {
        GateEndpoints {
            e1_fixed: p + v(0.0, 0.0, 1.0),
            e2_fixed: p - v(0.0, 0.0, 1.0),
            psi_d: 0.0,
            p_gate_fixed: p,
            psi_gate_cam: 0.0,
        }
    }

    fn supervisor(sequence: &[u32]) -> Supervisor {
        Supervisor::new(SupervisorConfig {
            sequence: sequence.to_vec(),
            motion: Motion {
                speed: 1.0,
                accel: 10.0,
                yaw_rate: 1.0,
                yaw_accel: 10.0,
            },
            hover: v(0.0, 1.0, 0.0),
            hover_psi: 0.0,
            cross_radius: 0.1,
            base_hz: BASE,
        })
    }

    /// Runs `ticks` with the mission on and a body that tracks the set-point exactly
    /// (`track`) or is absent.
    fn fly(s: &mut Supervisor, map: &MissionMap, ticks: std::ops::Range<Tick>, track: bool) {
        for t in ticks {
            let body = s.reference(t).p;
            s.advance(t, true, map, track.then_some(&body));
        }
    }

    #[test]
    fn walks_the_sequence_and_hovers_while_the_next_gate_is_unknown() {
        let mut s = supervisor(&[3, 5]);
        let mut map = MissionMap::new(0.1, Norm::Euclidean);
        // off: the hover point, whatever the map says
        assert_eq!(s.phase(), Phase::Off);
        assert_eq!(s.reference(0).p, v(0.0, 1.0, 0.0));
        // on, gate 3 unknown: waiting, hovering in place at rest
        s.advance(0, true, &map, Some(&v(0.0, 1.0, 0.0)));
        assert_eq!(s.phase(), Phase::Waiting);
        let st = s.status();
        assert!(st.waiting && !st.complete);
        assert_eq!((st.target_index, st.target_id, st.crossed), (0, 3, 0));
        let tg = s.target(&map);
        assert_eq!(
            (tg.gate_id, tg.known, tg.phase),
            (3, false, Phase::Waiting.code())
        );
        fly(&mut s, &map, 1..100, true);
        let r = s.reference(99);
        assert_eq!((r.p, r.v), (v(0.0, 1.0, 0.0), Vector3::zeros()));
        // gate 3 appears: approach E1, then cross to E2
        let g3 = gate(v(0.0, 1.0, -2.0));
        map.update(3, &g3);
        s.advance(100, true, &map, Some(&v(0.0, 1.0, 0.0)));
        assert_eq!(s.phase(), Phase::Approach);
        let tg = s.target(&map);
        assert_eq!((tg.gate_id, tg.known, tg.e1_fixed), (3, true, g3.e1_fixed));
        // E1 is 1 m away: 1.1 s at 1 m/s and 10 m/s²; then E1 -> E2 is 2 m, 2.1 s
        fly(&mut s, &map, 101..100 + 111, true);
        assert_eq!(s.phase(), Phase::Cross);
        assert_eq!(s.reference(210).p, g3.e1_fixed);
        fly(&mut s, &map, 211..211 + 211, true);
        // crossed gate 3; gate 5 unknown: waiting at E2 of gate 3
        assert_eq!(s.phase(), Phase::Waiting);
        let st = s.status();
        assert_eq!((st.target_index, st.target_id, st.crossed), (1, 5, 1));
        assert_eq!(s.reference(500).p, g3.e2_fixed);
        assert_eq!(s.complete_tick(), None);
        // gate 5 appears: approach and cross, then complete at its E2
        let g5 = gate(v(0.0, 1.0, -4.0));
        map.update(5, &g5);
        fly(&mut s, &map, 500..1000, true);
        assert_eq!(s.phase(), Phase::Complete);
        let st = s.status();
        assert!(st.complete && !st.waiting);
        assert_eq!(
            (st.target_index, st.target_id, st.crossed),
            (2, u32::MAX, 2)
        );
        assert_eq!(s.reference(1000).p, g5.e2_fixed);
        let done = s.complete_tick().unwrap();
        assert!((500..1000).contains(&done));
        let tg = s.target(&map);
        assert_eq!(
            (tg.gate_id, tg.known, tg.phase),
            (u32::MAX, false, Phase::Complete.code())
        );
        // complete stays complete, and its tick does not move
        fly(&mut s, &map, 1000..1100, true);
        assert_eq!(
            (s.phase(), s.complete_tick()),
            (Phase::Complete, Some(done))
        );
    }

    #[test]
    fn without_a_measured_body_nothing_is_reached() {
        let mut s = supervisor(&[1]);
        let mut map = MissionMap::new(0.1, Norm::Euclidean);
        map.update(1, &gate(v(0.0, 1.0, -2.0)));
        // the reference reaches E1 after 1.1 s, but no body: still approaching
        fly(&mut s, &map, 0..500, false);
        assert_eq!(s.phase(), Phase::Approach);
        assert!(s.reference(499).done);
        // a body far from E1 does not count either
        s.advance(500, true, &map, Some(&v(0.0, 1.0, 0.0)));
        assert_eq!(s.phase(), Phase::Approach);
        // within cross_radius it does
        s.advance(501, true, &map, Some(&v(0.05, 1.0, -1.0)));
        assert_eq!(s.phase(), Phase::Cross);
    }

    #[test]
    fn a_moved_gate_restarts_the_segment_from_the_reference() {
        let mut s = supervisor(&[1]);
        let mut map = MissionMap::new(0.1, Norm::Euclidean);
        map.update(1, &gate(v(0.0, 1.0, -4.0)));
        fly(&mut s, &map, 0..50, true);
        assert_eq!(s.phase(), Phase::Approach);
        let before = s.reference(50);
        // the gate is measured 0.5 m to the right: replaced, revision 1
        let moved = gate(v(0.5, 1.0, -4.0));
        map.update(1, &moved);
        s.advance(50, true, &map, Some(&before.p));
        assert_eq!(s.phase(), Phase::Approach);
        // the new segment starts where the reference was: no jump
        assert_eq!(s.reference(50).p, before.p);
        assert_ne!(s.reference(60).v, before.v, "towards the moved E1");
        fly(&mut s, &map, 51..1000, true);
        assert_eq!(s.phase(), Phase::Complete);
        assert_eq!(s.reference(1000).p, moved.e2_fixed);
    }

    #[test]
    fn mission_off_glides_home_and_on_again_resumes_at_the_current_gate() {
        let mut s = supervisor(&[1]);
        let mut map = MissionMap::new(0.1, Norm::Euclidean);
        map.update(1, &gate(v(0.0, 1.0, -4.0)));
        fly(&mut s, &map, 0..100, true);
        assert_eq!(s.phase(), Phase::Approach);
        let away = s.reference(100).p;
        assert!(away.z < -0.5, "{away:?}");
        // off: a segment from the reference to the hover point
        s.advance(100, false, &map, Some(&away));
        assert_eq!(s.phase(), Phase::Off);
        assert_eq!(s.reference(100).p, away);
        for t in 101..400 {
            s.advance(t, false, &map, None);
        }
        assert_eq!(s.reference(400).p, v(0.0, 1.0, 0.0));
        assert_eq!(s.status().target_id, 1);
        // on again: waiting for one release, then approaching gate 1 from the hover point
        s.advance(400, true, &map, Some(&v(0.0, 1.0, 0.0)));
        assert_eq!(s.phase(), Phase::Approach);
        assert_eq!(s.reference(400).p, v(0.0, 1.0, 0.0));
    }

    #[test]
    fn an_empty_sequence_is_complete_at_once() {
        let mut s = supervisor(&[]);
        let map = MissionMap::new(0.1, Norm::Euclidean);
        s.advance(7, true, &map, None);
        assert_eq!(s.phase(), Phase::Complete);
        let st = s.status();
        assert!(st.complete && st.target_id == u32::MAX && st.crossed == 0);
        // reached without crossing: no completion tick (nothing was flown)
        assert_eq!(s.complete_tick(), None);
        assert_eq!(s.reference(7).p, v(0.0, 1.0, 0.0));
    }
}
