//! `planner_core`: the mission planner of the gate mission (thesis 5.2, 5.6, 5.6.1,
//! Fig. 5.7). It keeps the mission map up to date from the gates the camera sees
//! (`updateMap()`, 5.6, [`crate::update_map`]), each paired with the pose at its
//! capture instant ([`crate::pose_ring`]), and runs the supervisor
//! ([`crate::supervisor`]: phases, gate sequence, straight lines E1 → E2 through each
//! gate, hover while the next gate is unknown) on it. This file is the block: it
//! validates its inputs, feeds the map and the supervisor and publishes what the
//! supervisor says.
//!
//! # Frames
//! Set-points and the map are in the fixed frame (x horizontal, y altitude up, z from
//! the origin marker towards the drone; heading ψ about +y_fixed, 0 facing −z_fixed).
//! Gate detections are tag poses in the camera frame (x right, y down, z forward) of
//! DART-2's body-fixed forward camera, mounted at `q_cb` in the body frame (FRD).
//!
//! # Ports
//! * in `pose` ([`Pose`], required): body in the fixed frame (T265). Only valid,
//!   finite samples are used; a stale pose (`Io::is_stale`: its producer stopped) is no
//!   pose (the supervisor holds). Columns `pose.p_fixed.x` ... `pose.valid`.
//! * in `gates` ([`MarkerDetections`], required): gate tags seen in one frame. Only a
//!   sample published after the previous release (`io.fresh`) updates the map. While
//!   the input is stale (the camera's process stopped) the mission is suspended as if
//!   switched off.
//! * in `mode` ([`FlightMode`], optional): the mission runs while
//!   `autonomous && mission`. Not wired: the mission runs from the start (simulated
//!   runs). Wired but never published: off.
//! * out `setpoint` ([`Setpoint`]): `setpoint.p_fixed.x|y|z`, `setpoint.v_fixed.*`,
//!   `setpoint.psi`.
//! * out `status` ([`MissionStatus`]): `status.target_index`, `status.target_id`,
//!   `status.crossed`, `status.waiting`, `status.complete`.
//! * out `target` ([`GateTarget`]): the current gate and its map entry, for the
//!   display overlay of Fig. 5.8 (5.7): `target.gate_id`, `target.known`,
//!   `target.phase` (a [`Phase`] code: 0 off, 1 waiting, 2 approach, 3 cross,
//!   4 complete), `target.e1_fixed.*`, `target.e2_fixed.*`, `target.psi_d`,
//!   `target.p_gate_fixed.*`.
//!
//! # Pairing detections with the pose at capture time (5.4)
//! A detection carries the `capture_tick` of its frame, and arrives 100-200 ms later.
//! The block keeps the last [`POSE_HISTORY`](crate::pose_ring::POSE_HISTORY) valid pose
//! samples with their publication ticks (`io.read_stamped`) in a [`PoseRing`] and pairs
//! each detection with the sample whose tick is closest to `capture_tick` (ties: the
//! later one). When none is within `pose_match` seconds the detection is dropped and
//! counted. The publication tick of the T265 pose is its capture tick plus its 5-6 ms
//! latency; run the planner at the pose rate (200 Hz, the default) so that every pose
//! sample is kept: the ring then covers 320 ms.
//!
//! Only gates whose id is in `sequence` enter the map: others cannot affect the
//! mission, and this guarantees that the map (capacity 16) always has room.
//!
//! # Supervisor (5.6.1, Fig. 5.7)
//! [`Supervisor`] holds the phases (`Off`, `Waiting`, `Approach`, `Cross`,
//! `Complete`), when a point counts as reached (the reference there **and** the body
//! within `cross_radius`), the retargeting when a gate's map entry is replaced, and the
//! reference of each segment ([`crate::go_to_point::straight_line`]: turn in place at
//! `yaw_rate`, then a straight line at `speed`, both with trapezoidal profiles). The
//! block adds one thing: `stop_after` seconds after `Complete` it calls
//! `ctx.request_stop("mission complete")` (negative: never).
//!
//! # Parameters
//! `sequence` (ids, required), `o1`, `o2` (m, gate heading frame), `q_cb` (m, body
//! FRD), `eta` (m), `confirm` (frames, [`crate::update_map`]), `eta_norm`
//! (`euclidean`|`per_axis`), `speed` (m/s), `accel` (m/s²), `yaw_rate` (rad/s),
//! `yaw_accel` (rad/s²), `hover` (m, fixed), `hover_psi` (rad), `cross_radius` (m),
//! `pose_match` (s), `stop_after` (s); seconds become ticks by `BuildContext::ticks`
//! (the nearest tick). See `docs/mission.md` for defaults and ranges.
//!
//! # Safe behaviour
//! Non-finite or non-normalisable poses and detections are rejected and counted
//! ([`PlannerStats`]); the last good pose is kept. An invalid pose (`valid = false`)
//! stops progress (the set-point holds, or finishes its current straight segment,
//! which never leaves the planned path). The set-point never jumps: every change of
//! target starts from the current reference.

use crate::gate_endpoints::{BodyPose, CameraMount, gate_endpoints};
use crate::go_to_point::Motion;
use crate::pose_ring::PoseRing;
use crate::supervisor::{Supervisor, SupervisorConfig};
use crate::update_map::{MAP_CAPACITY, MissionMap, Norm};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{
    FlightMode, GateTarget, Health, MarkerDetections, MissionStatus, Phase, Pose, Setpoint,
};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};
use nalgebra::{UnitQuaternion, Vector3};

const POSE: In<Pose> = In::new(0, "pose", "body pose, fixed frame (T265)").required();
const GATES: In<MarkerDetections> = In::new(
    1,
    "gates",
    "gate tags in the camera frame, with capture_tick",
)
.required();
const MODE: In<FlightMode> = In::new(
    2,
    "mode",
    "flight mode: mission runs while autonomous && mission (unwired: always)",
);
const SETPOINT: Out<Setpoint> = Out::new(0, "setpoint", "set-point, fixed frame");
const STATUS: Out<MissionStatus> = Out::new(1, "status", "mission progress");
const TARGET: Out<GateTarget> = Out::new(
    2,
    "target",
    "current gate id and endpoints E1, E2 (fixed frame), for the display",
);
const REJECTED_POSES: Counter = Counter::new(
    0,
    "rejected_poses",
    "pose samples with non-finite values or a non-normalisable attitude",
);
const REJECTED_MARKERS: Counter = Counter::new(
    1,
    "rejected_markers",
    "gate tags with non-finite values, a bad quaternion or a non-vertical gate",
);
const UNMATCHED: Counter = Counter::new(
    2,
    "unmatched_detections",
    "detections with no pose sample within pose_match of their capture tick",
);
const IGNORED: Counter = Counter::new(
    3,
    "ignored_markers",
    "gate tags whose id is not in the sequence (not an error)",
);
const MAP_FULL: Counter = Counter::new(4, "map_full", "new gate ids refused: the map was full");
const MAP_REJECTED: Counter = Counter::new(5, "map_rejected", "non-finite map entries refused");
const HEALTH: Out<Health> = Out::health(
    3,
    &[
        REJECTED_POSES.spec(),
        REJECTED_MARKERS.spec(),
        UNMATCHED.spec(),
        IGNORED.spec(),
        MAP_FULL.spec(),
        MAP_REJECTED.spec(),
    ],
);

const F: f64 = 100.0;

pub const SPEC: BlockSpec = BlockSpec {
    kind: "planner_core",
    doc: "Gate-mission supervisor (5.6.1, Fig. 5.7): updates the mission map from gate \
          detections paired with the pose at capture time (5.4-5.15), walks the gate \
          sequence and flies straight lines E1 -> E2 through each gate; hovers while the \
          next gate is unknown. Fixed frame: y altitude up, z towards the drone.",
    inputs: &[POSE.spec(), GATES.spec(), MODE.spec()],
    outputs: &[SETPOINT.spec(), STATUS.spec(), TARGET.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "sequence",
            ParamKind::IntList {
                min: 0,
                max: 4_294_967_294,
            },
            "1",
        )
        .doc("ids of the gates to cross, in order (at most 16 distinct)"),
        ParamSpec::new("o1", ParamKind::Vec3 { min: -F, max: F }, "m")
            .default("(0.0, 0.0, 1.0)")
            .doc("offset of E1 in the gate heading frame (+z: in front of the gate)"),
        ParamSpec::new("o2", ParamKind::Vec3 { min: -F, max: F }, "m")
            .default("(0.0, 0.0, -1.0)")
            .doc("offset of E2 in the gate heading frame (-z: behind the gate)"),
        ParamSpec::new(
            "q_cb",
            ParamKind::Vec3 {
                min: -1.0,
                max: 1.0,
            },
            "m",
        )
        .default("(0.0, 0.0, 0.0)")
        .doc("camera optical centre in the body frame (FRD)"),
        ParamSpec::new(
            "eta",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "m",
        )
        .default("0.1")
        .doc("map update threshold of (5.15): replace an entry when d >= eta"),
        ParamSpec::new("confirm", ParamKind::Int { min: 1, max: 100 }, "frames")
            .default("1")
            .doc("consecutive differing detections that replace a map entry (1: the thesis)"),
        ParamSpec::new(
            "eta_norm",
            ParamKind::Str {
                choices: &["euclidean", "per_axis"],
            },
            "1",
        )
        .default("\"euclidean\"")
        .doc("distance of (5.15): Euclidean norm or per-axis (max) comparison"),
        ParamSpec::new(
            "speed",
            ParamKind::Float {
                min: 0.01,
                max: 5.0,
            },
            "m/s",
        )
        .default("0.1")
        .doc("cruise speed of the straight segments (thesis missions: 0.1 and 0.8)"),
        ParamSpec::new(
            "yaw_rate",
            ParamKind::Float {
                min: 0.01,
                max: 10.0,
            },
            "rad/s",
        )
        .default("0.5")
        .doc("turn-in-place rate before each segment"),
        ParamSpec::new(
            "accel",
            ParamKind::Float {
                min: 0.01,
                max: 20.0,
            },
            "m/s^2",
        )
        .default("0.5")
        .doc("acceleration and deceleration of the straight segments (trapezoidal profile)"),
        ParamSpec::new(
            "yaw_accel",
            ParamKind::Float {
                min: 0.01,
                max: 50.0,
            },
            "rad/s^2",
        )
        .default("1.0")
        .doc("angular acceleration of the turns in place"),
        ParamSpec::new("hover", ParamKind::Vec3 { min: -F, max: F }, "m")
            .default("(0.0, 1.0, 0.0)")
            .doc("hover point (fixed frame) while the mission is off"),
        ParamSpec::new(
            "hover_psi",
            ParamKind::Float {
                min: -std::f64::consts::PI,
                max: std::f64::consts::PI,
            },
            "rad",
        )
        .default("0.0")
        .doc("heading while the mission is off"),
        ParamSpec::new(
            "cross_radius",
            ParamKind::Float {
                min: 0.001,
                max: 5.0,
            },
            "m",
        )
        .default("0.2")
        .doc("a point (E1, E2) is reached when the reference is there and the body within this"),
        ParamSpec::new("pose_match", ParamKind::Float { min: 0.0, max: 1.0 }, "s")
            .default("0.05")
            .doc("largest |pose tick - capture tick| accepted when pairing a detection"),
        ParamSpec::new(
            "stop_after",
            ParamKind::Float {
                min: -1.0,
                max: 3600.0,
            },
            "s",
        )
        .default("2.0")
        .doc("request the end of the run this long after completion (negative: never)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    build,
    portable: true,
};

/// Counters of rejected input.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlannerStats {
    /// Pose samples with non-finite values or a non-normalisable attitude.
    pub rejected_poses: u64,
    /// Gate tags with non-finite values, a bad quaternion or a non-vertical gate.
    pub rejected_markers: u64,
    /// Detections with no pose sample within `pose_match` of their capture tick.
    pub unmatched_detections: u64,
    /// Gate tags whose id is not in the sequence (ignored, not an error).
    pub ignored_markers: u64,
}

/// The `planner_core` block.
pub struct PlannerCore {
    o1: Vector3<f64>,
    o2: Vector3<f64>,
    mount: CameraMount,
    match_ticks: u64,
    stop_ticks: Option<u64>,
    map: MissionMap,
    ring: PoseRing,
    last_pose_tick: Option<Tick>,
    /// The measured body position, while the pose is valid.
    body: Option<Vector3<f64>>,
    supervisor: Supervisor,
    stop_sent: bool,
    stats: PlannerStats,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(PlannerCore::from_params(p, ctx)?))
}

fn normalise(q: &UnitQuaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let c = q.into_inner();
    let n = c.norm();
    (n.is_finite() && (0.5..2.0).contains(&n)).then(|| UnitQuaternion::new_unchecked(c / n))
}

impl PlannerCore {
    /// Builds the block from validated parameters (the registry's `build`).
    pub fn from_params(p: &Params, ctx: &BuildContext) -> Result<Self, ParamError> {
        let seq = p.i64_list("sequence")?;
        if seq.is_empty() {
            return Err(ParamError::new("sequence", "needs at least one gate id"));
        }
        let mut sequence = Vec::with_capacity(seq.len());
        for id in seq {
            let id = u32::try_from(id)
                .ok()
                .filter(|i| *i != u32::MAX)
                .ok_or_else(|| ParamError::new("sequence", format!("bad gate id {id}")))?;
            sequence.push(id);
        }
        let mut distinct = sequence.clone();
        distinct.sort_unstable();
        distinct.dedup();
        if distinct.len() > MAP_CAPACITY {
            return Err(ParamError::new(
                "sequence",
                format!(
                    "{} distinct gate ids; the mission map holds {MAP_CAPACITY}",
                    distinct.len()
                ),
            ));
        }
        let norm_name = p.string("eta_norm")?;
        let norm = Norm::from_name(&norm_name)
            .ok_or_else(|| ParamError::new("eta_norm", "expected euclidean or per_axis"))?;
        let stop_after = p.f64("stop_after")?;
        let stop_ticks = if stop_after >= 0.0 {
            Some(ctx.ticks("stop_after", stop_after)?)
        } else {
            None
        };
        let supervisor = Supervisor::new(SupervisorConfig {
            sequence,
            motion: Motion {
                speed: p.f64("speed")?,
                accel: p.f64("accel")?,
                yaw_rate: p.f64("yaw_rate")?,
                yaw_accel: p.f64("yaw_accel")?,
            },
            hover: p.vec3("hover")?,
            hover_psi: p.f64("hover_psi")?,
            cross_radius: p.f64("cross_radius")?,
            base_hz: ctx.base_hz,
        });
        Ok(Self {
            o1: p.vec3("o1")?,
            o2: p.vec3("o2")?,
            mount: CameraMount::forward(p.vec3("q_cb")?),
            match_ticks: ctx.ticks("pose_match", p.f64("pose_match")?)?,
            stop_ticks,
            map: MissionMap::new(p.f64("eta")?, norm).confirming(p.u32("confirm")?),
            ring: PoseRing::new(),
            last_pose_tick: None,
            body: None,
            supervisor,
            stop_sent: false,
            stats: PlannerStats::default(),
        })
    }

    pub fn phase(&self) -> Phase {
        self.supervisor.phase()
    }

    pub fn map(&self) -> &MissionMap {
        &self.map
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    pub fn stats(&self) -> PlannerStats {
        self.stats
    }

    /// A pose sample published at `t`: checked, kept in the ring, and the measured body
    /// while it is valid. A sample seen before (the same `t`) is ignored.
    fn take_pose(&mut self, pose: &Pose, t: Tick) {
        if self.last_pose_tick == Some(t) {
            return;
        }
        self.last_pose_tick = Some(t);
        let finite = pose.p_fixed.iter().all(|c| c.is_finite()) && pose.psi.is_finite();
        let q = normalise(&pose.q_fixed_body).filter(|_| finite);
        let Some(q_fixed_body) = q else {
            self.stats.rejected_poses += 1;
            return; // keep the last good pose
        };
        if !pose.valid {
            self.body = None;
            return;
        }
        self.body = Some(pose.p_fixed);
        self.ring.push(
            t,
            BodyPose {
                p_fixed: pose.p_fixed,
                q_fixed_body,
            },
        );
    }

    /// updateMap (5.6, Fig. 5.6) with the gates of one frame, each paired with the pose
    /// at the frame's capture tick.
    fn ingest(&mut self, det: &MarkerDetections) {
        if det.count == 0 {
            return;
        }
        let Some(body) = self.ring.nearest(det.capture_tick, self.match_ticks) else {
            self.stats.unmatched_detections += 1;
            return;
        };
        for m in det.iter() {
            if !self.supervisor.sequence().contains(&m.id) {
                self.stats.ignored_markers += 1;
                continue;
            }
            let g = normalise(&m.q_cam_marker).and_then(|q| {
                gate_endpoints(&m.p_marker_cam, &q, &body, &self.mount, &self.o1, &self.o2)
            });
            match g {
                Some(g) => {
                    self.map.update(m.id, &g);
                }
                None => self.stats.rejected_markers += 1,
            }
        }
    }

    /// The supervisor's release at `tick` with the mission switch `on`: the set-point,
    /// the status and the target to publish.
    fn supervise(&mut self, tick: Tick, on: bool) -> (Setpoint, MissionStatus, GateTarget) {
        self.supervisor
            .advance(tick, on, &self.map, self.body.as_ref());
        let r = self.supervisor.reference(tick);
        let setpoint = Setpoint {
            p_fixed: r.p,
            v_fixed: r.v,
            psi: r.psi,
        };
        (
            setpoint,
            self.supervisor.status(),
            self.supervisor.target(&self.map),
        )
    }

    /// `stop_after` has passed since the mission became complete, for the first time.
    fn stop_due(&mut self, tick: Tick) -> bool {
        let due = match (self.supervisor.complete_tick(), self.stop_ticks) {
            (Some(done), Some(after)) => !self.stop_sent && tick.saturating_sub(done) >= after,
            _ => false,
        };
        self.stop_sent |= due;
        due
    }
}

impl Block for PlannerCore {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let tick = ctx.tick;
        match io.read_live_stamped(POSE) {
            Some((pose, t)) => {
                let pose = *pose;
                self.take_pose(&pose, t);
            }
            // its producer stopped (`Io::is_stale`): no pose, the supervisor holds
            None if io.is_stale(POSE) => self.body = None,
            None => {}
        }
        if let Some(det) = io.fresh(GATES) {
            let det = *det;
            self.ingest(&det);
        }
        // the mission runs while switched on and the camera is alive (gates not stale;
        // a camera that stopped suspends it: the set-point glides to the hover point)
        let on = if io.is_wired(MODE) {
            io.read_live(MODE)
                .is_some_and(|m| m.autonomous && m.mission)
        } else {
            true
        } && !io.is_stale(GATES);
        let (setpoint, status, target) = self.supervise(tick, on);
        io.write(SETPOINT, setpoint);
        io.write(STATUS, status);
        io.write(TARGET, target);
        let s = self.stats;
        io.count_to(REJECTED_POSES, s.rejected_poses);
        io.count_to(REJECTED_MARKERS, s.rejected_markers);
        io.count_to(UNMATCHED, s.unmatched_detections);
        io.count_to(IGNORED, s.ignored_markers);
        io.count_to(MAP_FULL, self.map.full_count);
        io.count_to(MAP_REJECTED, self.map.rejected_count);
        if self.stop_due(tick) {
            ctx.request_stop("mission complete");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gate_endpoints::GateEndpoints;
    use dart_framework::msg::Phase;
    use dart_framework::msg::frames::wrap_pi;
    use dart_framework::msg::frames::{q_fixed_body_level, rot_heading};
    use dart_framework::msg::{AnySlot, MarkerPose, Slot};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const BASE: u64 = 200;

    struct Harness {
        block: PlannerCore,
        pose: Slot<Pose>,
        gates: Slot<MarkerDetections>,
        mode: Slot<FlightMode>,
        mode_wired: bool,
        outputs: Vec<Box<dyn AnySlot>>,
        prev: Option<Tick>,
        rng: ChaCha8Rng,
        stop: Option<String>,
    }

    impl Harness {
        fn new(params: &[(&str, &str)], mode_wired: bool) -> Self {
            let p = Params::resolve(SPEC.params, params).unwrap();
            let ctx = BuildContext {
                name: "planner".into(),
                rate_hz: BASE as u32,
                base_hz: BASE,
            };
            Self {
                block: PlannerCore::from_params(&p, &ctx).unwrap(),
                pose: Slot::default(),
                gates: Slot::default(),
                mode: Slot::default(),
                mode_wired,
                outputs: SPEC.outputs.iter().map(|o| o.msg.new_slot()).collect(),
                prev: None,
                rng: ChaCha8Rng::seed_from_u64(1),
                stop: None,
            }
        }

        fn publish_pose(&mut self, p: Vector3<f64>, psi: f64, t: Tick) {
            self.pose.value = Pose {
                p_fixed: p,
                v_fixed: Vector3::zeros(),
                q_fixed_body: q_fixed_body_level(psi),
                psi,
                valid: true,
            };
            self.pose.tick = Some(t);
        }

        fn step(&mut self, t: Tick) -> (Setpoint, MissionStatus) {
            let inputs: [Option<&dyn AnySlot>; 3] = [
                Some(&self.pose),
                Some(&self.gates),
                self.mode_wired.then_some(&self.mode as &dyn AnySlot),
            ];
            let mut io = Io::new(&SPEC, &inputs, &mut self.outputs, self.prev);
            let mut ctx = Context::new(t, t, BASE, BASE as u32, &mut self.rng, &mut self.stop);
            self.block.step(&mut io, &mut ctx);
            assert_eq!(io.fault(), None);
            self.prev = Some(t);
            let sp = self.outputs[0]
                .as_any()
                .downcast_ref::<Slot<Setpoint>>()
                .unwrap()
                .value;
            let st = self.outputs[1]
                .as_any()
                .downcast_ref::<Slot<MissionStatus>>()
                .unwrap()
                .value;
            (sp, st)
        }

        fn target(&self) -> GateTarget {
            self.outputs[2]
                .as_any()
                .downcast_ref::<Slot<GateTarget>>()
                .unwrap()
                .value
        }
    }

    /// A vertical gate: centre and the heading of its face normal.
    #[derive(Clone, Copy)]
    struct Gate {
        id: u32,
        p: Vector3<f64>,
        yaw: f64,
    }

    impl Gate {
        fn normal(&self) -> Vector3<f64> {
            Vector3::new(libm::sin(self.yaw), 0.0, libm::cos(self.yaw))
        }
        fn e1(&self) -> Vector3<f64> {
            self.p + self.normal()
        }
        fn e2(&self) -> Vector3<f64> {
            self.p - self.normal()
        }
    }

    /// An independent camera model: the gate's pose in the camera of a level body at
    /// (p, psi), if in a 90-degree field of view within 10 m.
    fn see(g: &Gate, p: &Vector3<f64>, psi: f64) -> Option<MarkerPose> {
        let q_fixed_cam =
            q_fixed_body_level(psi) * CameraMount::forward(Vector3::zeros()).q_cam_body.inverse();
        let pc = q_fixed_cam.inverse() * (g.p - p);
        let visible = pc.z > 0.3 && pc.x.abs() < pc.z && pc.y.abs() < pc.z && pc.norm() < 10.0;
        visible.then(|| MarkerPose {
            id: g.id,
            p_marker_cam: pc,
            q_cam_marker: q_fixed_cam.inverse() * rot_heading(g.yaw),
        })
    }

    fn gates() -> [Gate; 3] {
        [
            Gate {
                id: 0,
                p: Vector3::new(0.0, 1.0, -2.0),
                yaw: 0.0,
            },
            Gate {
                id: 1,
                p: Vector3::new(1.0, 1.0, -5.0),
                yaw: 0.3,
            },
            Gate {
                id: 2,
                p: Vector3::new(0.0, 1.2, -8.0),
                yaw: -0.2,
            },
        ]
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    const LATENCY: u64 = 20; // 100 ms at 200 Hz
    const CAM_EVERY: u64 = 6; // about 33 Hz

    #[test]
    fn scripted_three_gate_mission() {
        let world = gates();
        let mut h = Harness::new(
            &[
                ("sequence", "[0, 1, 2]"),
                ("speed", "1.0"),
                ("yaw_rate", "1.0"),
                ("eta", "0.05"),
                ("cross_radius", "0.05"),
                ("stop_after", "0.5"),
            ],
            true,
        );
        let hover = Vector3::new(0.0, 1.0, 0.0);
        let mission_on_at = 100;
        let camera_on_at = 200;
        let mut history: Vec<(Vector3<f64>, f64)> = Vec::new(); // pose at tick
        let mut sp = Setpoint {
            p_fixed: hover,
            v_fixed: Vector3::zeros(),
            psi: 0.0,
        };
        let mut phases: Vec<Phase> = Vec::new();
        let mut crossed_ids: Vec<u32> = Vec::new();
        let mut last_status = MissionStatus::default();
        let mut waiting_gate1_since: Option<Tick> = None;
        let mut gate1_revealed = false;
        let mut stop_tick = None;
        for t in 0..20_000u64 {
            // the drone tracks perfectly: its pose is the previous set-point
            h.publish_pose(sp.p_fixed, sp.psi, t);
            history.push((sp.p_fixed, sp.psi));
            h.mode.value = FlightMode {
                autonomous: true,
                mission: t >= mission_on_at,
            };
            h.mode.tick = Some(t);
            if t >= camera_on_at && t % CAM_EVERY == 0 {
                let c = t - LATENCY;
                let (p, psi) = history[c as usize];
                let mut det = MarkerDetections {
                    capture_tick: c,
                    ..Default::default()
                };
                for g in world.iter().filter(|g| g.id != 1 || gate1_revealed) {
                    if let Some(m) = see(g, &p, psi) {
                        det.push(m);
                    }
                }
                h.gates.value = det;
                h.gates.tick = Some(t);
            }
            let prev_sp = sp;
            let (s, st) = h.step(t);
            sp = s;
            // the set-point never jumps: at most one tick at `speed`
            assert!(
                (sp.p_fixed - prev_sp.p_fixed).norm() <= 1.0 / BASE as f64 + 1e-12,
                "jump at {t}"
            );
            if phases.last() != Some(&h.block.phase()) {
                let ph = h.block.phase();
                // where each phase starts, the set-point is at the true endpoint
                match ph {
                    Phase::Cross => {
                        let g = world[st.target_index as usize];
                        assert!(close(&sp.p_fixed, &g.e1(), 1e-9), "E1 of {}", g.id);
                        assert!(wrap_pi(sp.psi - g.yaw).abs() < 1e-9);
                        // out `target`: this gate and its true endpoints
                        let tg = h.target();
                        assert_eq!(
                            (tg.gate_id, tg.known, tg.phase),
                            (g.id, true, Phase::Cross.code())
                        );
                        assert!(close(&tg.e1_fixed, &g.e1(), 1e-9));
                        assert!(close(&tg.e2_fixed, &g.e2(), 1e-9));
                        assert!(close(&tg.p_gate_fixed, &g.p, 1e-9));
                        assert!(wrap_pi(tg.psi_d - g.yaw).abs() < 1e-9);
                    }
                    Phase::Waiting | Phase::Complete if t > mission_on_at + 1 => {
                        let g = world[st.target_index as usize - 1];
                        assert!(close(&sp.p_fixed, &g.e2(), 1e-9), "E2 of {}", g.id);
                    }
                    _ => {}
                }
                phases.push(ph);
            }
            if st.crossed > last_status.crossed {
                crossed_ids.push(last_status.target_id);
            }
            if t < mission_on_at {
                assert_eq!(sp.p_fixed, hover);
                assert_eq!(h.block.phase(), Phase::Off);
            }
            if st.waiting && st.target_id == 1 {
                let since = *waiting_gate1_since.get_or_insert(t);
                // hovering in place at E2 of gate 0 while gate 1 is unknown
                assert!(close(&sp.p_fixed, &world[0].e2(), 1e-9));
                assert_eq!(sp.v_fixed, Vector3::zeros());
                assert!(!h.block.map().contains(1));
                let tg = h.target();
                assert_eq!(
                    (tg.gate_id, tg.known, tg.phase),
                    (1, false, Phase::Waiting.code())
                );
                assert_eq!(tg.e1_fixed, Vector3::zeros());
                if t - since >= 200 {
                    gate1_revealed = true;
                }
            }
            if st.complete {
                assert!(close(&sp.p_fixed, &world[2].e2(), 1e-9));
                let tg = h.target();
                assert_eq!(
                    (tg.gate_id, tg.known, tg.phase),
                    (u32::MAX, false, Phase::Complete.code())
                );
            }
            last_status = st;
            if h.stop.is_some() {
                stop_tick = Some(t);
                break;
            }
        }
        assert_eq!(
            phases,
            vec![
                Phase::Off,
                Phase::Waiting,
                Phase::Approach,
                Phase::Cross,
                Phase::Waiting,
                Phase::Approach,
                Phase::Cross,
                Phase::Approach,
                Phase::Cross,
                Phase::Complete
            ]
        );
        assert_eq!(crossed_ids, vec![0, 1, 2]);
        assert!(last_status.complete && last_status.crossed == 3);
        assert_eq!(last_status.target_id, u32::MAX);
        assert_eq!(h.stop.as_deref(), Some("mission complete"));
        let done = h.block.supervisor().complete_tick().unwrap();
        assert_eq!(stop_tick.unwrap() - done, 100, "0.5 s at 200 Hz");
        // the map holds the true gates: detections were paired with the capture pose
        for g in &world {
            let e = h.block.map().get(g.id).unwrap();
            assert!(close(&e.gate.p_gate_fixed, &g.p, 1e-9));
            assert!(close(&e.gate.e1_fixed, &g.e1(), 1e-9));
            assert_eq!(e.revision, 0, "exact detections never replace");
        }
        assert_eq!(h.block.stats().unmatched_detections, 0);
    }

    #[test]
    fn jitter_below_eta_keeps_the_map_and_a_move_retargets_smoothly() {
        use rand::Rng;
        let gate = Gate {
            id: 4,
            p: Vector3::new(0.5, 1.0, -3.0),
            yaw: 0.0,
        };
        let mut h = Harness::new(
            &[
                ("sequence", "[4]"),
                ("speed", "0.5"),
                ("accel", "20.0"),
                ("yaw_accel", "50.0"),
                ("eta", "0.05"),
                ("hover", "(0.0, 1.0, 0.0)"),
            ],
            false,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut sp_prev: Option<Setpoint> = None;
        let mut first: Option<GateEndpoints> = None;
        for t in 0..200u64 {
            // a stationary drone at the hover point (pose valid), jittery detections
            h.publish_pose(Vector3::new(0.0, 1.0, 0.0), 0.0, t);
            let mut m = see(&gate, &Vector3::new(0.0, 1.0, 0.0), 0.0).unwrap();
            let j = 0.012;
            m.p_marker_cam += Vector3::new(
                rng.random_range(-j..j),
                rng.random_range(-j..j),
                rng.random_range(-j..j),
            );
            let mut det = MarkerDetections {
                capture_tick: t,
                ..Default::default()
            };
            det.push(m);
            h.gates.value = det;
            h.gates.tick = Some(t);
            let (sp, _) = h.step(t);
            let e = *h.block.map().get(4).unwrap();
            let f = *first.get_or_insert(e.gate);
            assert_eq!(e.revision, 0, "jitter < eta must not update the map");
            assert_eq!(e.gate, f);
            if let Some(p) = sp_prev {
                assert!((sp.p_fixed - p.p_fixed).norm() <= 0.5 / BASE as f64 + 1e-12);
            }
            sp_prev = Some(sp);
        }
        assert_eq!(h.block.phase(), Phase::Approach);
        // the gate is re-detected 0.3 m to the right: replaced, segment recomputed
        let moved = Gate {
            p: gate.p + Vector3::new(0.3, 0.0, 0.0),
            ..gate
        };
        for t in 200..2000u64 {
            let p_now = sp_prev.unwrap().p_fixed;
            h.publish_pose(p_now, 0.0, t);
            if t == 200 {
                let mut det = MarkerDetections {
                    capture_tick: t,
                    ..Default::default()
                };
                det.push(see(&moved, &p_now, 0.0).unwrap());
                h.gates.value = det;
                h.gates.tick = Some(t);
            }
            let (sp, _) = h.step(t);
            let p = sp_prev.unwrap();
            assert!(
                (sp.p_fixed - p.p_fixed).norm() <= 0.5 / BASE as f64 + 1e-12,
                "no jump at {t}"
            );
            sp_prev = Some(sp);
        }
        let e = h.block.map().get(4).unwrap();
        assert_eq!(e.revision, 1);
        assert!(close(&e.gate.e1_fixed, &moved.e1(), 1e-9));
        // the block ended where the moved gate's E2 is, mission complete
        assert_eq!(h.block.phase(), Phase::Complete);
        assert!(close(&sp_prev.unwrap().p_fixed, &moved.e2(), 1e-9));
    }

    #[test]
    fn garbage_pose_and_unmatched_detections_are_counted() {
        let gate = gates()[0];
        let mut h = Harness::new(&[("sequence", "[0]")], false);
        h.publish_pose(Vector3::new(0.0, 1.0, 0.0), 0.0, 0);
        h.step(0);
        h.pose.value.p_fixed.x = f64::NAN;
        h.pose.tick = Some(1);
        let (sp, _) = h.step(1);
        assert_eq!(h.block.stats().rejected_poses, 1);
        assert!(sp.p_fixed.iter().all(|c| c.is_finite()));
        // a detection captured 1 s before any kept pose: dropped
        let mut det = MarkerDetections {
            capture_tick: 0,
            ..Default::default()
        };
        det.push(see(&gate, &Vector3::new(0.0, 1.0, 0.0), 0.0).unwrap());
        h.publish_pose(Vector3::new(0.0, 1.0, 0.0), 0.0, 300);
        // drop the tick-0 pose from consideration by a far capture tick
        det.capture_tick = 1000;
        h.gates.value = det;
        h.gates.tick = Some(300);
        h.step(300);
        assert_eq!(h.block.stats().unmatched_detections, 1);
        assert!(h.block.map().is_empty());
        // NaN in a marker: rejected
        let mut det2 = det;
        det2.capture_tick = 300;
        det2.markers[0].p_marker_cam.y = f64::NAN;
        h.gates.value = det2;
        h.gates.tick = Some(301);
        h.step(301);
        assert_eq!(h.block.stats().rejected_markers, 1);
        // a non-sequence id is ignored, not stored
        let mut det3 = det2;
        det3.markers[0] = see(&gate, &Vector3::new(0.0, 1.0, 0.0), 0.0).unwrap();
        det3.markers[0].id = 9;
        h.gates.value = det3;
        h.gates.tick = Some(302);
        h.step(302);
        assert_eq!(h.block.stats().ignored_markers, 1);
        assert!(h.block.map().is_empty());
    }

    #[test]
    fn mission_off_glides_back_to_hover_and_bad_params_fail() {
        let gate = gates()[0];
        let mut h = Harness::new(
            &[
                ("sequence", "[0]"),
                ("speed", "1.0"),
                ("accel", "20.0"),
                ("yaw_accel", "50.0"),
            ],
            true,
        );
        let mut sp = Setpoint::default();
        for t in 0..400u64 {
            let p = if t == 0 {
                Vector3::new(0.0, 1.0, 0.0)
            } else {
                sp.p_fixed
            };
            h.publish_pose(p, sp.psi, t);
            h.mode.value = FlightMode {
                autonomous: true,
                mission: t < 100,
            };
            h.mode.tick = Some(t);
            if t == 0 {
                let mut det = MarkerDetections::default();
                det.push(see(&gate, &p, 0.0).unwrap());
                h.gates.value = det;
                h.gates.tick = Some(0);
            }
            let prev = sp;
            sp = h.step(t).0;
            if t > 0 {
                assert!((sp.p_fixed - prev.p_fixed).norm() <= 1.0 / BASE as f64 + 1e-12);
            }
            if t == 99 {
                assert_eq!(h.block.phase(), Phase::Approach);
                assert!(sp.p_fixed.z < -0.4);
            }
        }
        assert_eq!(h.block.phase(), Phase::Off);
        assert_eq!(sp.p_fixed, Vector3::new(0.0, 1.0, 0.0));
        // parameters
        let ctx = BuildContext {
            name: "p".into(),
            rate_hz: 200,
            base_hz: 200,
        };
        let bad = |given: &[(&str, &str)]| {
            let p = Params::resolve(SPEC.params, given).unwrap();
            PlannerCore::from_params(&p, &ctx).err().unwrap().param
        };
        assert_eq!(bad(&[("sequence", "[]")]), "sequence");
        let many = format!("{:?}", (0..17).collect::<Vec<i64>>());
        assert_eq!(bad(&[("sequence", many.as_str())]), "sequence");
        assert!(Params::resolve(SPEC.params, &[("sequence", "[-1]")]).is_err());
        // repeated ids are fine (a loop over the same gates)
        let p = Params::resolve(SPEC.params, &[("sequence", "[0, 1, 0, 1]")]).unwrap();
        assert!(PlannerCore::from_params(&p, &ctx).is_ok());
    }
}
