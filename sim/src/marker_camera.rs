//! `marker_camera`: the vision system as a sensor (thesis 4.2, 4.5, 5.3): which
//! markers and gate tags of the [`World`] the camera sees, and the pose it reports
//! for each, with distance-dependent noise, dropouts and vision latency. It replaces
//! camera + detector + PnP in simulation; it does not render images.
//!
//! **Camera pose** (fixed frame). Camera axes are x right, y down, z optical axis;
//! the camera sits at `p_cam_body` (body FRD, m) from the centre of thrust:
//! p_cam = p_body + R_fixed_body p_cam_body. Orientation, by `gimbal`:
//! * `none` (DART-1.0, fixed forward camera): q_fixed_cam = q_fixed_body · q_body_cam,
//!   with q_body_cam the inverse of `frames::r_cam_body` (z_cam = x_body).
//! * `2dof` (DART-1.1): level in roll and pitch, follows the yaw:
//!   q_fixed_cam = q_level(ψ_body) · q_body_cam.
//! * `3dof` (DART-1.2): a fixed world orientation, looking along −z_fixed (at the
//!   marker) when `gimbal_psi` = 0: q_fixed_cam = q_level(gimbal_psi) · q_body_cam.
//!
//! plus an optional white angular jitter of the mount (`mount_jitter`, rad; −1 picks
//! 2e-3 rad for `none`, 0 with a gimbal: an assumption standing for the vibration the
//! gimbal removes, 3.2.7).
//!
//! **Measurement** of a tag with centre P and rotation R_m (fixed frame):
//! Q^c = R_cam_fixed (P − p_cam) (4.1), q_cam_marker = q_cam_fixed · q_fixed_marker (Φ of
//! 4.5 as a rotation). It is reported when: z^c > 0, |Q^c| <= `max_range`, the tag's
//! face points at the camera within `max_view_angle`, its four corners project inside
//! the image (pinhole u = fx x/z + c_x, v = fx y/z + c_y, c = size/2, no distortion),
//! its apparent side fx·size/z^c >= `min_pixels`, and a Bernoulli(`dropout`) draw
//! keeps it. Noise, from the table of [`super::noise_table`] indexed by the apparent
//! side s = fx·size/z^c, for a tag at distance d = |Q^c|:
//!
//! ```text
//! Q^c_meas = Q^c + d · L (σ_lat n_1, σ_lat n_2, b_depth + σ_depth n_3)   (all of (s, θ))
//! q_meas   = F · q_cam_marker · exp(σ_att · n)       (rotation vector, marker frame)
//! ```
//!
//! with L the line-of-sight axes (bearing across, range along,
//! [`line_of_sight_axes`]), all σ and b_depth (the range bias of small blurred tags) multiplied by
//! `noise_scale`; F is the identity, or with probability flip(s, θ)
//! the planar pose ambiguity ([`flip_ambiguity`]: the other IPPE solution). The default table and `min_pixels` (14.1 px) are
//! fitted to the rendered path (`camera_render` → `marker_detector`, `dart
//! vision-fit`), so that `dart sim` and `dart sim --vision rendered` agree on accuracy.
//! The thesis's real system measured 4.2 mm std of the altitude at 4 m (4.6.1, real
//! images, 3-DOF gimbal, "likely explained by the transient dynamics of the gimbal"):
//! a bearing error 17 times the rendered one (0.24 mm there), which `noise_scale`
//! cannot reproduce alone since it scales the range error too.
//!
//! **Latency** (LET): frames are captured every rate/`fps` releases; each is held in
//! a fixed ring and written by the release whose publication tick is capture +
//! `latency`, carrying `capture_tick`. `latency` must be a whole number of the block's
//! periods (0.15 s needs 60 Hz or 20 Hz, not 30 Hz), at least one period; keep the
//! default deadline. Defaults: 30 fps at rate 60, 0.15 s (Raspicam, 5.3; the thesis
//! also measured 0.2 s on the Pi with VISP, 4.7, and 0.1 s on the Jetson, 5.3).
//!
//! Ports: in `state` ([`BodyState`]); out `markers` ([`MarkerDetections`], columns
//! `markers.capture_tick`, `markers.count`, `markers.markers.0.id`,
//! `markers.markers.0.p_marker_cam.x`, `markers.markers.0.q_cam_marker.w`, ...). A frame
//! without visible tags is published with count 0. Out `pose` ([`CameraPose`], with the
//! mount jitter and `capture_tick`) feeds the rendered path (`camera_render` →
//! `marker_detector`, one LET period each at the camera's rate): it is published at
//! capture + latency − 2 periods (at least one period), so that the detections of the
//! rendered path are published at capture + latency like `markers`.
//!
//! Safe behaviour: a non-finite state skips the capture (counted in `rejected`); tags
//! beyond [`dart_framework::msg::MAX_MARKERS`] in one frame are dropped (counted in `overflow`).
//!
//! Faults (parameter `faults`, [`crate::fault`], docs/faults.md): `stall` publishes no
//! frame (and no camera pose) whose publication falls in the window (a hung capture or
//! detector thread; frames resume afterwards without a backlog); `occlusion` empties
//! every frame captured in the window (count 0: something in front of the tags);
//! `flips` gives each detection of a frame captured in the window the other solution
//! of the planar pose ambiguity with probability `value.x` (default 0.5: a storm of
//! flips, drawn from the block's generator after the frame's own draws).

use super::fault::Schedule;
use super::noise_table::{
    DEFAULT_NOISE_TABLE, NoiseTable, Row, flip_ambiguity, line_of_sight_axes, view_angle,
};
use super::world::{DEFAULT_WORLD, Tag, World};
use super::{delay::DelayLine, delay::latency_periods, finite_state, gauss, gauss3};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::{heading_fixed, q_fixed_body_level, r_cam_body};
use dart_framework::msg::{BodyState, CameraPose, Health, MarkerDetections, MarkerPose};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;

const STATE: In<BodyState> = In::new(0, "state", "Plant truth").required();
const REJECTED: Counter = Counter::new(0, "rejected", "captures skipped: the state was not finite");
const OVERFLOW: Counter = Counter::new(
    1,
    "overflow",
    "visible tags dropped: a frame holds at most MAX_MARKERS",
);
const HEALTH: Out<Health> = Out::health(2, &[REJECTED.spec(), OVERFLOW.spec()]);
const MARKERS: Out<MarkerDetections> = Out::new(
    0,
    "markers",
    "Detections in the camera frame, with capture tick",
);
const POSE: Out<CameraPose> = Out::new(
    1,
    "pose",
    "Camera pose of each frame, two periods ahead of `markers` (rendered vision)",
);

const fn float(
    name: &'static str,
    min: f64,
    max: f64,
    default: &'static str,
    unit: &'static str,
    doc: &'static str,
) -> ParamSpec {
    ParamSpec::new(name, ParamKind::Float { min, max }, unit)
        .default(default)
        .doc(doc)
}

pub const SPEC: BlockSpec = BlockSpec {
    kind: "marker_camera",
    doc: "Simulated marker vision: tags of the world seen by a fixed or gimballed pinhole camera \
          (FOV, range, facing), pose noise by apparent tag size (fitted to rendered frames), \
          dropouts, LET latency (4.2, 4.5, 5.3); camera pose for rendered vision.",
    inputs: &[STATE.spec()],
    outputs: &[MARKERS.spec(), POSE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("world", ParamKind::ron::<World>("World"), "m")
            .default(DEFAULT_WORLD)
            .doc("markers and gates in the fixed frame (see sim/world.rs)"),
        ParamSpec::new(
            "gimbal",
            ParamKind::Str {
                choices: &["none", "2dof", "3dof"],
            },
            "1",
        )
        .default("\"none\"")
        .doc("none: fixed forward camera; 2dof: level, follows yaw; 3dof: fixed world orientation"),
        float(
            "gimbal_psi",
            -std::f64::consts::PI,
            std::f64::consts::PI,
            "0.0",
            "rad",
            "3dof: camera heading about +y_fixed (0 looks along -z_fixed)",
        ),
        ParamSpec::new(
            "p_cam_body",
            ParamKind::Vec3 {
                min: -1.0,
                max: 1.0,
            },
            "m",
        )
        .default("(0.08, 0.0, 0.05)")
        .doc("camera optical centre in the body frame (FRD) (assumed)"),
        float(
            "mount_jitter",
            -1.0,
            0.1,
            "-1.0",
            "rad",
            "white angular jitter of the camera (-1: 2e-3 without gimbal, 0 with)",
        ),
        ParamSpec::new("fps", ParamKind::Int { min: 1, max: 1000 }, "Hz")
            .default("30")
            .doc("frame rate; the block rate must be a multiple"),
        float(
            "latency",
            0.0,
            2.0,
            "0.15",
            "s",
            "capture to publication (a whole number of block periods)",
        ),
        float(
            "fx",
            1.0,
            1e5,
            "500.0",
            "px",
            "focal length in pixels (fx = fy)",
        ),
        ParamSpec::new(
            "width",
            ParamKind::Int {
                min: 1,
                max: 100_000,
            },
            "px",
        )
        .default("660")
        .doc("image width"),
        ParamSpec::new(
            "height",
            ParamKind::Int {
                min: 1,
                max: 100_000,
            },
            "px",
        )
        .default("660")
        .doc("image height"),
        float(
            "margin",
            0.0,
            1000.0,
            "2.0",
            "px",
            "corners must project this far inside the image",
        ),
        float(
            "max_range",
            0.0,
            1000.0,
            "6.0",
            "m",
            "maximum detection distance",
        ),
        float(
            "min_pixels",
            0.0,
            10_000.0,
            "14.1",
            "px",
            "minimum apparent tag side",
        ),
        float(
            "max_view_angle",
            0.0,
            std::f64::consts::FRAC_PI_2,
            "1.2",
            "rad",
            "maximum angle between the tag normal and the line of sight",
        ),
        ParamSpec::new(
            "noise_table",
            ParamKind::ron::<Vec<Row>>(
                "[(side, view, lateral, depth, attitude, flip, depth_bias)]",
            ),
            "px, rad, rad, 1, rad, 1, 1",
        )
        .default(DEFAULT_NOISE_TABLE)
        .doc("grid by apparent side and view angle: std of lateral/d, depth/d, attitude; flip probability; mean depth/d"),
        float(
            "noise_scale",
            0.0,
            100.0,
            "1.0",
            "1",
            "multiplies every std and the bias of noise_table",
        ),
        float(
            "dropout",
            0.0,
            1.0,
            "0.02",
            "1",
            "probability that a visible tag is missed in a frame",
        ),
        super::fault::param(
            "fault windows (docs/faults.md): stall, occlusion, flips (value.x = flip probability)",
        ),
    ],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 60,
    build,
    portable: true,
};

/// Gimbal type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gimbal {
    None,
    TwoDof,
    ThreeDof,
}

/// Camera model and noise parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraConfig {
    pub gimbal: Gimbal,
    pub gimbal_psi: f64,
    pub p_cam_body: Vector3<f64>,
    pub mount_jitter: f64,
    pub fx: f64,
    pub width: f64,
    pub height: f64,
    pub margin: f64,
    pub max_range: f64,
    pub min_pixels: f64,
    pub max_view_angle: f64,
    /// Multiplies every std of the noise table.
    pub noise_scale: f64,
    pub dropout: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            gimbal: Gimbal::None,
            gimbal_psi: 0.0,
            p_cam_body: Vector3::new(0.08, 0.0, 0.05),
            mount_jitter: 0.0,
            fx: 500.0,
            width: 660.0,
            height: 660.0,
            margin: 2.0,
            max_range: 6.0,
            min_pixels: 14.1,
            max_view_angle: 1.2,
            noise_scale: 1.0,
            dropout: 0.02,
        }
    }
}

/// Fault kinds of the camera (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFault {
    Stall,
    Occlusion,
    Flips,
}

const FAULT_KINDS: &[(&str, CameraFault, Vector3<f64>)] = &[
    ("stall", CameraFault::Stall, Vector3::new(0.0, 0.0, 0.0)),
    (
        "occlusion",
        CameraFault::Occlusion,
        Vector3::new(0.0, 0.0, 0.0),
    ),
    ("flips", CameraFault::Flips, Vector3::new(0.5, 0.0, 0.0)),
];

/// The simulated camera.
pub struct MarkerCamera {
    pub cfg: CameraConfig,
    tags: Vec<Tag>,
    q_body_cam: UnitQuaternion<f64>,
    /// Releases between captures.
    decimation: u64,
    latency_ticks: u64,
    period_ticks: u64,
    ring: DelayLine<MarkerDetections>,
    pose_ring: DelayLine<CameraPose>,
    /// Pose-error model.
    pub noise: NoiseTable,
    /// Captures skipped because the state was not finite.
    pub rejected: u64,
    /// Visible tags dropped because a frame holds at most `MAX_MARKERS`.
    pub overflow: u64,
    /// Fault windows.
    pub faults: Schedule<CameraFault>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let world: World = p.parse("world")?;
    world.validate().map_err(|e| ParamError::new("world", e))?;
    let gimbal = match p.string("gimbal")?.as_str() {
        "2dof" => Gimbal::TwoDof,
        "3dof" => Gimbal::ThreeDof,
        _ => Gimbal::None,
    };
    let jitter = p.f64("mount_jitter")?;
    let mount_jitter = if jitter < 0.0 {
        if gimbal == Gimbal::None { 2e-3 } else { 0.0 }
    } else {
        jitter
    };
    let cfg = CameraConfig {
        gimbal,
        gimbal_psi: p.f64("gimbal_psi")?,
        p_cam_body: p.vec3("p_cam_body")?,
        mount_jitter,
        fx: p.f64("fx")?,
        width: p.i64("width")? as f64,
        height: p.i64("height")? as f64,
        margin: p.f64("margin")?,
        max_range: p.f64("max_range")?,
        min_pixels: p.f64("min_pixels")?,
        max_view_angle: p.f64("max_view_angle")?,
        noise_scale: p.f64("noise_scale")?,
        dropout: p.f64("dropout")?,
    };
    let fps = p.u32("fps")?;
    if !ctx.rate_hz.is_multiple_of(fps) {
        return Err(ParamError::new(
            "fps",
            format!(
                "the block rate {} Hz is not a multiple of {fps} fps",
                ctx.rate_hz
            ),
        ));
    }
    let n = latency_periods(p.f64("latency")?, ctx.rate_hz)
        .map_err(|e| ParamError::new("latency", e))?;
    let period_ticks = ctx.base_hz / u64::from(ctx.rate_hz);
    let rows: Vec<Row> = p.parse("noise_table")?;
    let noise = NoiseTable::new(&rows).map_err(|e| ParamError::new("noise_table", e))?;
    let mut cam = MarkerCamera::new(cfg, &world, u64::from(ctx.rate_hz / fps), n, period_ticks);
    cam.noise = noise;
    cam.faults = Schedule::from_params(p, ctx, FAULT_KINDS)?;
    Ok(Box::new(cam))
}

impl MarkerCamera {
    /// `decimation` releases per frame, latency of `latency_periods` block periods of
    /// `period_ticks` ticks each.
    pub fn new(
        cfg: CameraConfig,
        world: &World,
        decimation: u64,
        latency_periods: u64,
        period_ticks: u64,
    ) -> Self {
        let frames_in_flight = latency_periods / decimation.max(1) + 2;
        Self {
            cfg,
            tags: world.tags(),
            q_body_cam: UnitQuaternion::from_rotation_matrix(&r_cam_body()).inverse(),
            decimation: decimation.max(1),
            latency_ticks: latency_periods * period_ticks,
            period_ticks,
            ring: DelayLine::new(frames_in_flight as usize),
            pose_ring: DelayLine::new(frames_in_flight as usize),
            noise: NoiseTable::default(),
            rejected: 0,
            overflow: 0,
            faults: Schedule::default(),
        }
    }

    /// A frame captured at `tick` with the occlusion and flip faults applied.
    fn faulted(
        &self,
        mut frame: MarkerDetections,
        tick: u64,
        rng: &mut impl Rng,
    ) -> MarkerDetections {
        if self.faults.active(CameraFault::Occlusion, tick).is_some() {
            frame.count = 0;
            frame.markers = Default::default();
        }
        if let Some(w) = self.faults.active(CameraFault::Flips, tick) {
            let n = (frame.count as usize).min(frame.markers.len());
            for m in frame.markers.iter_mut().take(n) {
                if rng.random::<f64>() < w.value.x {
                    m.q_cam_marker =
                        flip_ambiguity(&m.p_marker_cam, &m.q_cam_marker) * m.q_cam_marker;
                }
            }
        }
        frame
    }

    /// Camera position and orientation in the fixed frame (without jitter).
    pub fn camera_pose(&self, s: &BodyState) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let p = s.p_fixed + s.q_fixed_body * self.cfg.p_cam_body;
        let q = match self.cfg.gimbal {
            Gimbal::None => s.q_fixed_body * self.q_body_cam,
            Gimbal::TwoDof => q_fixed_body_level(heading_fixed(&s.q_fixed_body)) * self.q_body_cam,
            Gimbal::ThreeDof => q_fixed_body_level(self.cfg.gimbal_psi) * self.q_body_cam,
        };
        (p, q)
    }

    fn visible(
        &self,
        tag: &Tag,
        p_cam: &Vector3<f64>,
        q_cam_fixed: &UnitQuaternion<f64>,
        p_marker_cam: &Vector3<f64>,
    ) -> bool {
        let c = &self.cfg;
        let d = p_marker_cam.norm();
        if p_marker_cam.z <= 0.0
            || d > c.max_range
            || c.fx * tag.size / p_marker_cam.z < c.min_pixels
        {
            return false;
        }
        let normal = tag.q_fixed_marker * Vector3::z();
        let to_cam = p_cam - tag.p_fixed;
        if to_cam.dot(&normal) <= to_cam.norm() * libm::cos(c.max_view_angle) {
            return false;
        }
        let h = tag.size / 2.0;
        [(-h, -h), (h, -h), (h, h), (-h, h)].iter().all(|(x, y)| {
            let pc = q_cam_fixed
                * (tag.p_fixed + tag.q_fixed_marker * Vector3::new(*x, *y, 0.0) - p_cam);
            if pc.z <= 0.0 {
                return false;
            }
            let u = c.fx * pc.x / pc.z + c.width / 2.0;
            let v = c.fx * pc.y / pc.z + c.height / 2.0;
            u >= c.margin && u <= c.width - c.margin && v >= c.margin && v <= c.height - c.margin
        })
    }

    /// The camera pose of a frame captured from the truth `s`, with the mount jitter.
    pub fn frame_pose(&self, s: &BodyState, tick: u64, rng: &mut impl Rng) -> CameraPose {
        let (p_cam, q_fixed_cam) = self.camera_pose(s);
        let q_fixed_cam = if self.cfg.mount_jitter > 0.0 {
            q_fixed_cam * UnitQuaternion::from_scaled_axis(gauss3(rng) * self.cfg.mount_jitter)
        } else {
            q_fixed_cam
        };
        CameraPose {
            p_cam_fixed: p_cam,
            q_fixed_cam,
            capture_tick: tick,
        }
    }

    /// The detections of a frame captured at `tick` from the truth `s`.
    pub fn capture(&mut self, s: &BodyState, tick: u64, rng: &mut impl Rng) -> MarkerDetections {
        let pose = self.frame_pose(s, tick, rng);
        self.detect(&pose, rng)
    }

    /// What the camera at `pose` detects: visible tags with the noise of the table.
    fn detect(&mut self, pose: &CameraPose, rng: &mut impl Rng) -> MarkerDetections {
        let mut out = MarkerDetections {
            capture_tick: pose.capture_tick,
            ..Default::default()
        };
        let p_cam = pose.p_cam_fixed;
        let q_cam_fixed = pose.q_fixed_cam.inverse();
        let c = self.cfg;
        for tag in &self.tags {
            let p_marker_cam = q_cam_fixed * (tag.p_fixed - p_cam);
            if !self.visible(tag, &p_cam, &q_cam_fixed, &p_marker_cam) {
                continue;
            }
            if c.dropout > 0.0 && rng.random::<f64>() < c.dropout {
                continue;
            }
            let d = p_marker_cam.norm();
            let q_true = q_cam_fixed * tag.q_fixed_marker;
            let sigma = self.noise.sigma(
                c.fx * tag.size / p_marker_cam.z,
                view_angle(&p_marker_cam, &q_true),
            );
            let (s_lat, s_depth) = (
                c.noise_scale * sigma.lateral * d,
                c.noise_scale * sigma.depth * d,
            );
            // bearing across the line of sight, range along it
            let noise = line_of_sight_axes(&p_marker_cam)
                * Vector3::new(
                    gauss(rng) * s_lat,
                    gauss(rng) * s_lat,
                    gauss(rng) * s_depth + c.noise_scale * sigma.depth_bias * d,
                );
            let q_solved = if sigma.flip > 0.0 && rng.random::<f64>() < sigma.flip {
                flip_ambiguity(&p_marker_cam, &q_true) * q_true
            } else {
                q_true
            };
            let q_cam_marker = q_solved
                * UnitQuaternion::from_scaled_axis(gauss3(rng) * (c.noise_scale * sigma.attitude));
            let pushed = out.push(MarkerPose {
                id: tag.id,
                p_marker_cam: p_marker_cam + noise,
                q_cam_marker,
            });
            if !pushed {
                self.overflow += 1;
            }
        }
        out
    }

    /// Ticks from capture to the publication of `pose`: two periods less than the
    /// latency (rendering and detection, one LET period each, follow), at least one.
    fn pose_delay_ticks(&self) -> u64 {
        self.latency_ticks
            .saturating_sub(2 * self.period_ticks)
            .max(self.period_ticks)
    }

    /// One release at tick `tick`, number `k`: capture when due, then the detections
    /// and the camera pose to write now (published at `tick` + one period), if any.
    pub fn release(
        &mut self,
        s: Option<&BodyState>,
        tick: u64,
        k: u64,
        rng: &mut impl Rng,
    ) -> (Option<MarkerDetections>, Option<CameraPose>) {
        if k.is_multiple_of(self.decimation) {
            match s {
                Some(s) if finite_state(s) => {
                    let pose = self.frame_pose(s, tick, rng);
                    let frame = self.detect(&pose, rng);
                    let frame = self.faulted(frame, tick, rng);
                    self.ring.push(tick + self.latency_ticks, frame);
                    self.pose_ring.push(tick + self.pose_delay_ticks(), pose);
                }
                Some(_) => self.rejected += 1,
                None => {}
            }
        }
        let due = tick + self.period_ticks;
        let out = (
            self.ring.pop_due(due).map(|(_, f)| f),
            self.pose_ring.pop_due(due).map(|(_, p)| p),
        );
        if self.faults.active(CameraFault::Stall, due).is_some() {
            return (None, None);
        }
        out
    }
}

impl Block for MarkerCamera {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let s = io.read(STATE).copied();
        let (frame, pose) = self.release(s.as_ref(), ctx.tick, ctx.k, ctx.rng);
        if let Some(f) = frame {
            io.write(MARKERS, f);
        }
        if let Some(p) = pose {
            io.write(POSE, p);
        }
        io.count_to(REJECTED, self.rejected);
        io.count_to(OVERFLOW, self.overflow);
    }
}

#[cfg(test)]
mod tests {
    use super::super::world::Marker;
    use super::*;
    use dart_framework::msg::MAX_MARKERS;
    use dart_framework::msg::frames::q_fixed_body_level;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn hover_at(p: Vector3<f64>, psi: f64) -> BodyState {
        BodyState {
            p_fixed: p,
            q_fixed_body: q_fixed_body_level(psi),
            ..Default::default()
        }
    }

    fn quiet() -> CameraConfig {
        CameraConfig {
            noise_scale: 0.0,
            dropout: 0.0,
            p_cam_body: Vector3::zeros(),
            ..Default::default()
        }
    }

    fn cam(cfg: CameraConfig) -> MarkerCamera {
        MarkerCamera::new(cfg, &World::default(), 1, 1, 1)
    }

    #[test]
    fn marker_straight_ahead_is_on_the_optical_axis() {
        let mut c = cam(quiet());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = c.capture(&hover_at(Vector3::new(0.0, 0.0, 4.0), 0.0), 7, &mut rng);
        assert_eq!((d.count, d.capture_tick), (1, 7));
        let m = d.markers[0];
        assert!(
            (m.p_marker_cam - Vector3::new(0.0, 0.0, 4.0)).norm() < 1e-12,
            "{:?}",
            m.p_marker_cam
        );
        // the marker faces the camera: its z axis points back at the camera (−z_cam),
        // its x axis (right) is the camera's x, its y (up) is −y_cam (down)
        assert!((m.q_cam_marker * Vector3::z() + Vector3::z()).norm() < 1e-12);
        assert!((m.q_cam_marker * Vector3::x() - Vector3::x()).norm() < 1e-12);
        // drone 0.5 m to the right (+x_fixed) and 0.2 m up: the marker is left and below
        let d = c.capture(&hover_at(Vector3::new(0.5, 0.2, 4.0), 0.0), 8, &mut rng);
        assert!((d.markers[0].p_marker_cam - Vector3::new(-0.5, 0.2, 4.0)).norm() < 1e-12);
    }

    #[test]
    fn offset_and_gimbals() {
        let mut cfg = quiet();
        cfg.p_cam_body = Vector3::new(0.1, 0.0, 0.05); // 10 cm forward, 5 cm below
        let tilted = BodyState {
            p_fixed: Vector3::new(0.0, 0.0, 4.0),
            q_fixed_body: q_fixed_body_level(0.0)
                * UnitQuaternion::from_euler_angles(0.0, -0.1, 0.0),
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // fixed camera pitched down by 0.1 rad sees the marker above the axis
        let mut c = cam(cfg);
        let p_cam = tilted.p_fixed + tilted.q_fixed_body * cfg.p_cam_body;
        let m = c.capture(&tilted, 0, &mut rng).markers[0];
        let expect = (c.camera_pose(&tilted).1.inverse()) * (Vector3::zeros() - p_cam);
        assert!((m.p_marker_cam - expect).norm() < 1e-12);
        assert!(m.p_marker_cam.y < -0.3, "{:?}", m.p_marker_cam);
        // 2-DOF: level camera; the marker's image coordinates only see the offset
        cfg.gimbal = Gimbal::TwoDof;
        let mut c = cam(cfg);
        let m = c.capture(&tilted, 0, &mut rng).markers[0];
        let expect = Vector3::new(-p_cam.x, p_cam.y, p_cam.z);
        assert!(
            (m.p_marker_cam - expect).norm() < 1e-12,
            "{:?} {:?}",
            m.p_marker_cam,
            expect
        );
        // 2-DOF follows yaw, 3-DOF does not
        let yawed = hover_at(Vector3::new(0.0, 0.0, 4.0), 0.3);
        let m2 = c.capture(&yawed, 0, &mut rng).markers[0];
        assert!(
            (m2.p_marker_cam.x - 4.0 * libm::sin(0.3f64)).abs() < 0.05,
            "{:?}",
            m2.p_marker_cam
        );
        cfg.gimbal = Gimbal::ThreeDof;
        let mut c = cam(cfg);
        let m3 = c.capture(&yawed, 0, &mut rng).markers[0];
        let p_cam = yawed.p_fixed + yawed.q_fixed_body * cfg.p_cam_body;
        assert!((m3.p_marker_cam - Vector3::new(-p_cam.x, p_cam.y, p_cam.z)).norm() < 1e-12);
    }

    #[test]
    fn fov_range_and_facing_gates() {
        let mut c = cam(quiet());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let seen =
            |c: &mut MarkerCamera, s: BodyState, rng: &mut ChaCha8Rng| c.capture(&s, 0, rng).count;
        // half FOV atan(330/500) = 33.4 deg: at 4 m the marker is lost ~2.6 m aside
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(2.4, 0.0, 4.0), 0.0), &mut rng),
            1
        );
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(2.8, 0.0, 4.0), 0.0), &mut rng),
            0
        );
        // min_pixels 14.1: a 0.16 m tag (80 px at 1 m) is lost between 5.6 and 5.7 m
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(0.0, 0.0, 5.6), 0.0), &mut rng),
            1
        );
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(0.0, 0.0, 5.7), 0.0), &mut rng),
            0
        );
        // range 6 m
        let mut c_range = cam(CameraConfig {
            min_pixels: 0.0,
            ..quiet()
        });
        assert_eq!(
            seen(
                &mut c_range,
                hover_at(Vector3::new(0.0, 0.0, 5.9), 0.0),
                &mut rng
            ),
            1
        );
        assert_eq!(
            seen(
                &mut c_range,
                hover_at(Vector3::new(0.0, 0.0, 6.1), 0.0),
                &mut rng
            ),
            0
        );
        // behind the marker, or looking away
        assert_eq!(
            seen(
                &mut c,
                hover_at(Vector3::new(0.0, 0.0, -4.0), std::f64::consts::PI),
                &mut rng
            ),
            0
        );
        assert_eq!(
            seen(
                &mut c,
                hover_at(Vector3::new(0.0, 0.0, 4.0), std::f64::consts::PI),
                &mut rng
            ),
            0
        );
        // grazing view: at 80 deg from the normal (> 1.2 rad) the tag is rejected
        let a = 80f64.to_radians();
        let s = hover_at(
            Vector3::new(-3.0 * libm::sin(a), 0.0, 3.0 * libm::cos(a)),
            -a,
        );
        assert_eq!(seen(&mut c, s, &mut rng), 0);
        let a = 60f64.to_radians();
        let s = hover_at(
            Vector3::new(-3.0 * libm::sin(a), 0.0, 3.0 * libm::cos(a)),
            -a,
        );
        assert_eq!(seen(&mut c, s, &mut rng), 1);
        // too small: min_pixels 12 px at fx 500 for 0.16 m means z <= 6.67 m
        let mut cfg = quiet();
        cfg.max_range = 100.0;
        cfg.min_pixels = 20.0; // z <= 4 m
        let mut c = cam(cfg);
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(0.0, 0.0, 3.9), 0.0), &mut rng),
            1
        );
        assert_eq!(
            seen(&mut c, hover_at(Vector3::new(0.0, 0.0, 4.1), 0.0), &mut rng),
            0
        );
    }

    #[test]
    fn noise_follows_the_table_by_apparent_side() {
        let mut cfg = quiet();
        cfg.noise_scale = 1.0;
        let mut c = cam(cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let table = NoiseTable::default();
        for d in [1.0, 2.0, 4.0] {
            let s = hover_at(Vector3::new(0.0, 0.0, d), 0.0);
            let n = 20_000;
            let (mut sx, mut mz, mut sz, mut sa) = (0.0, 0.0, 0.0, 0.0);
            for _ in 0..n {
                let m = c.capture(&s, 0, &mut rng).markers[0];
                sx += m.p_marker_cam.x * m.p_marker_cam.x;
                mz += m.p_marker_cam.z - d;
                sz += (m.p_marker_cam.z - d) * (m.p_marker_cam.z - d);
                let e = (UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
                    .inverse()
                    * m.q_cam_marker)
                    .scaled_axis();
                sa += e.x * e.x;
            }
            let sx = (sx / f64::from(n)).sqrt();
            let mz = mz / f64::from(n);
            let sz = (sz / f64::from(n) - mz * mz).sqrt();
            let sa = (sa / f64::from(n)).sqrt();
            // a 0.16 m tag facing the camera at d: side 500 * 0.16 / d px
            let want = table.sigma(80.0 / d, 0.0);
            let lat = want.lateral * d;
            assert!((sx / lat - 1.0).abs() < 0.03, "{d}: {sx} vs {lat}");
            assert!((sz / (want.depth * d) - 1.0).abs() < 0.03, "{d}: {sz}");
            // the mean depth error is the bias, to 3 standard errors
            let se = want.depth * d / f64::from(n).sqrt();
            assert!((mz - want.depth_bias * d).abs() < 3.0 * se, "{d}: {mz}");
            assert!((sa / want.attitude - 1.0).abs() < 0.03, "{d}: {sa}");
        }
    }

    #[test]
    fn pose_leads_the_detections_by_two_periods() {
        // 30 Hz block, base 33000 Hz (1100 ticks), latency 0.1 s = 3 periods
        let period = 1100;
        let mut c = MarkerCamera::new(quiet(), &World::default(), 1, 3, period);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = hover_at(Vector3::new(0.1, 0.2, 4.0), 0.3);
        let (mut poses, mut frames) = (vec![], vec![]);
        for k in 0..10u64 {
            let tick = k * period;
            let (f, p) = c.release(Some(&s), tick, k, &mut rng);
            if let Some(p) = p {
                poses.push((tick + period, p));
            }
            if let Some(f) = f {
                frames.push((tick + period, f.capture_tick));
            }
        }
        for (published, p) in &poses {
            assert_eq!(published - p.capture_tick, period);
            let (p_cam, q) = c.camera_pose(&s);
            assert!((p.p_cam_fixed - p_cam).norm() < 1e-15 && p.q_fixed_cam.angle_to(&q) < 1e-15);
        }
        for (published, cap) in &frames {
            assert_eq!(published - cap, 3 * period);
        }
        assert_eq!((poses.len(), frames.len()), (10, 8));
    }

    #[test]
    fn dropout_rate() {
        let mut cfg = quiet();
        cfg.dropout = 0.2;
        let mut c = cam(cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let s = hover_at(Vector3::new(0.0, 0.0, 3.0), 0.0);
        let n = 20_000;
        let seen: u32 = (0..n).map(|_| c.capture(&s, 0, &mut rng).count).sum();
        let p = 1.0 - f64::from(seen) / f64::from(n);
        // binomial std sqrt(0.2 * 0.8 / n) = 0.0028
        assert!((p - 0.2).abs() < 0.012, "{p}");
    }

    #[test]
    fn latency_is_exact_in_ticks() {
        // base 33000 Hz, block 60 Hz (550 ticks), 30 fps, 0.15 s = 9 periods = 4950 ticks
        let period = 550;
        let mut c = MarkerCamera::new(quiet(), &World::default(), 2, 9, period);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = hover_at(Vector3::new(0.0, 0.0, 4.0), 0.0);
        let mut published = Vec::new();
        for k in 0..60u64 {
            let tick = k * period;
            if let (Some(f), _) = c.release(Some(&s), tick, k, &mut rng) {
                published.push((tick + period, f.capture_tick));
            }
        }
        assert!(!published.is_empty());
        for (pub_tick, cap) in &published {
            assert_eq!(pub_tick - cap, 4950);
            assert_eq!(cap % (2 * period), 0, "captures every other release");
        }
        assert_eq!(published.len(), (60 - 8) / 2);
        assert_eq!(c.ring.overflows, 0);
    }

    #[test]
    fn world_with_many_tags_overflows_safely_and_nan_is_skipped() {
        let markers = (0..12)
            .map(|i| Marker {
                id: i,
                p_fixed: (f64::from(i) * 0.2 - 1.1, 0.0, 0.0),
                psi: 0.0,
                size: 0.16,
            })
            .collect();
        let w = World {
            markers,
            gates: vec![],
        };
        let mut c = MarkerCamera::new(quiet(), &w, 1, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = c.capture(&hover_at(Vector3::new(0.0, 0.0, 4.0), 0.0), 0, &mut rng);
        assert_eq!(d.count as usize, MAX_MARKERS);
        assert_eq!(c.overflow, 4);
        let mut bad = hover_at(Vector3::new(0.0, 0.0, 4.0), 0.0);
        bad.p_fixed.x = f64::NAN;
        assert!(c.release(Some(&bad), 0, 0, &mut rng).0.is_none());
        assert_eq!(c.rejected, 1);
    }

    #[test]
    fn same_seed_same_bits() {
        let mk = || MarkerCamera::new(CameraConfig::default(), &World::default(), 1, 1, 1);
        let (mut a, mut b) = (mk(), mk());
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        for i in 0..200 {
            let s = hover_at(Vector3::new(0.01 * f64::from(i), 0.0, 4.0), 0.0);
            assert_eq!(a.capture(&s, 0, &mut ra), b.capture(&s, 0, &mut rb));
        }
    }

    #[test]
    fn faults_stall_occlude_and_flip_in_their_windows() {
        let specs: Vec<crate::fault::FaultSpec> = ron::from_str(
            "[(kind: \"occlusion\", at: 0.1, duration: 0.1), \
              (kind: \"stall\", at: 0.3, duration: 0.1), \
              (kind: \"flips\", at: 0.5, duration: 0.1, value: (1.0, 0.0, 0.0))]",
        )
        .unwrap();
        // one release per tick at 100 ticks per second, latency one period
        let mut c = MarkerCamera::new(quiet(), &World::default(), 1, 1, 1);
        c.faults = Schedule::new(&specs, 100, FAULT_KINDS).unwrap();
        let mut clean = MarkerCamera::new(quiet(), &World::default(), 1, 1, 1);
        let (mut r, mut rc) = (ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(2));
        // at 1.5 m, 0.2 rad off the tag's normal the table has no natural flips, so the
        // clean camera never flips and the faulted one flips exactly in its window
        let s = hover_at(Vector3::new(0.3, 0.1, 1.5), 0.2);
        for k in 0..80u64 {
            let (f, pose) = c.release(Some(&s), k, k, &mut r);
            let (g, _) = clean.release(Some(&s), k, k, &mut rc);
            let g = g.unwrap();
            assert_eq!(g.count, 1);
            match k {
                // captured at k, published at k + 1: occluded captures are empty frames
                10..20 => assert_eq!(f.unwrap().count, 0, "{k}"),
                // publication ticks 30..40 are stalled: nothing, not even the camera pose
                29..39 => assert!(f.is_none() && pose.is_none(), "{k}"),
                50..60 => {
                    let (m, n) = (f.unwrap().markers[0], g.markers[0]);
                    assert_eq!(m.p_marker_cam, n.p_marker_cam);
                    let expect = flip_ambiguity(&n.p_marker_cam, &n.q_cam_marker) * n.q_cam_marker;
                    assert!(m.q_cam_marker.angle_to(&expect) < 1e-12, "{k}");
                    assert!(
                        m.q_cam_marker.angle_to(&n.q_cam_marker) > 0.01,
                        "{k}: a real flip"
                    );
                }
                // the flip draws shift the generator: after the storm only the count
                60.. => assert_eq!(f.unwrap().count, 1, "{k}"),
                _ => assert_eq!(f.unwrap(), g, "{k}: outside the windows, the clean frame"),
            }
        }
    }
}
