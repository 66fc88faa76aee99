//! Shared machinery of the four position estimators of thesis 4.5 (`fcf_cf`, `fcf_mf`,
//! `scf_mf_2dof`, `scf_mf_3dof`): their common ports and parameters, the thesis's Euler
//! rotation R_xyz(Φ) (4.9), the complementary attitude filter (4.6-4.7), the frame mapping
//! from the thesis's Q̂^f to our `Pose.p_fixed`, and the block that runs one of the four
//! equations (4.8/4.10, 4.5.3, 4.19-4.20, 4.21). Each equation lives in its own file; this
//! file holds everything they share (see `docs/estimators.md` for the derivations).
//!
//! # Frames
//!
//! * `cam`: x right, y down, z forward (optical axis). `Q^c` = `MarkerPose.p_marker_cam`,
//!   the marker centre seen from the camera. `q_cam_marker` rotates marker-axis vectors
//!   into the camera frame; the marker frame has the axes of the fixed frame.
//! * `fixed`: origin at the marker, x right (of a drone facing it), y up, z from the marker
//!   towards the drone.
//! * `t` ("thesis axes"): the camera axes of a level drone facing the marker with a fixed
//!   forward camera, i.e. levelled camera-like axes: x_t = x_fixed, y_t = −y_fixed (down),
//!   z_t = −z_fixed (towards the marker). `R_fixed_t = diag(1, −1, −1)`. The thesis's Q̂^f
//!   is the position of the *marker relative to the centre of thrust* in these axes, so the
//!   drone's position is `p_fixed = −R_fixed_t Q̂^f = diag(−1, 1, 1) Q̂^f`
//!   ([`p_fixed_from_q_hat`]).
//! * `Q_cb` (parameter `q_cb`): position of the **camera relative to the centre of thrust**,
//!   in the body frame FRD, m. Following the mathematics of (4.8)/(4.10): `Q^c + Q_cb` must
//!   be the marker relative to the centre of thrust (the thesis's Q^b), so Q_cb points from
//!   the centre of thrust to the camera (4.5.4's wording "centre of thrust with respect to
//!   the camera" has the opposite sign). The thesis adds it in camera axes; we express the
//!   body vector in the axes of a body-fixed forward camera, `Q_cb^c = r_cam_body · q_cb`.
//!
//! # R_xyz(Φ) (4.9)
//!
//! [`r_xyz`] is the matrix exactly as printed. It factors as
//! `R_xyz(Φ) = Rz(−φ) Ry(−ψ) Rx(−θ)` (active rotations about the camera axes), i.e. the
//! transpose of `Rx(θ) Ry(ψ) Rz(φ)`, the orientation of the (levelled) marker seen from the
//! camera. So φ turns about the optical axis z_cam (drone roll: φ = −roll), θ about x_cam
//! (φ-independent pitch: θ = −pitch) and ψ about y_cam, the vertical axis of a level camera
//! (ψ equals our heading ψ_fixed for a level drone). R_xyz(Φ) maps camera-axis vectors into
//! t axes: `R_xyz(Φ) = R_t_cam`. [`euler_xyz`] inverts it.
//!
//! # Complementary filter (4.6, 4.7)
//!
//! `Φ̂_{k+1} = λ (Φ̂_k + T Ω_k) + (1 − λ) Φ_k`. Ω_k are the rates of the Euler angles Φ. The
//! thesis takes the raw gyro rates; that is exact only for a level camera. We map the
//! gyro (body FRD, rad/s) into camera axes and through the exact Euler kinematics of the
//! factorisation above ([`euler_rates`]); at level it reduces to Ω = (−ω_z^c, −ω_x^c,
//! −ω_y^c), the raw rates with the signs of 4.9. The prediction `Φ̂ + TΩ` runs at every
//! release (the block's rate, 200 Hz in the thesis's fusion thread); the blend with the
//! vision attitude Φ_k runs when a new detection of the reference marker arrives, so λ
//! weighs one vision frame. The first vision attitude initialises Φ̂.
//!
//! # Timing
//!
//! A release that gets a *fresh* detection of the reference marker (`io.fresh`) computes
//! the position from that Q^c and the attitude at the current release; between frames the
//! last position is held (heading and attitude keep following the attitude source). The
//! vision latency (publication − `capture_tick`, 200 ms on the thesis's hardware) is NOT
//! compensated here: that is the job of `latency_filter` (4.23-4.30).
//!
//! # Safe behaviour
//!
//! Non-finite gyro, attitude or marker samples are rejected, counted on the `health`
//! output (`bad_gyro`, `bad_attitude`, `bad_marker`) and ignored; the block keeps its last good state. `valid` is false before the first fix,
//! for the MF variants until an attitude arrives, once the reference marker has not
//! been seen for longer than `hold_timeout` (the last position is held meanwhile), and
//! at once while `markers`, `imu` or (MF) `attitude` is stale (`Io::is_stale`: two
//! periods of its producer without a sample, e.g. its process died): the controller
//! holds.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::{heading_fixed, q_fixed_body_from_ned, r_cam_body, wrap_pi};
use dart_framework::msg::{Attitude, Health, ImuSample, MarkerDetections, MarkerPose, Pose};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, Context, In, Io, Out, ParamKind, ParamSpec, Params, PortSpec, RateSpec, Tick,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Input `imu`: gyro used by `fcf_cf` (4.7).
pub(crate) const IMU: In<ImuSample> = In::new(
    0,
    "imu",
    "IMU sample, body FRD; fcf_cf integrates its gyro (4.7)",
)
.required();
/// Input `attitude`: Madgwick output q_ned_body, used by the MF variants.
pub(crate) const ATTITUDE: In<Attitude> = In::new(
    1,
    "attitude",
    "Madgwick attitude q_ned_body; MF variants are invalid until it arrives, fcf_cf ignores it",
);
/// Input `markers`: vision detections in the camera frame.
pub(crate) const MARKERS: In<MarkerDetections> = In::new(
    2,
    "markers",
    "marker detections Q^c, Φ in the camera frame (4.1, 4.5)",
)
.required();
/// Output `pose`: centre of thrust in the fixed frame.
pub(crate) const POSE: Out<Pose> = Out::new(
    0,
    "pose",
    "Q̂^f mapped to the fixed frame: centre of thrust p_fixed, heading psi, valid",
);

/// The ports, identical for the four kinds so a graph swaps them by `kind` alone.
pub(crate) const INPUTS: &[PortSpec] = &[IMU.spec(), ATTITUDE.spec(), MARKERS.spec()];

const BAD_GYRO: Counter = Counter::new(0, "bad_gyro", "non-finite gyro readings (fcf_cf)");
const BAD_ATTITUDE: Counter = Counter::new(
    1,
    "bad_attitude",
    "non-finite or non-unit attitudes (MF variants)",
);
const BAD_MARKER: Counter = Counter::new(
    2,
    "bad_marker",
    "reference-marker sightings with a non-finite or zero position or a bad quaternion",
);
const HEALTH: Out<Health> = Out::health(
    1,
    &[BAD_GYRO.spec(), BAD_ATTITUDE.spec(), BAD_MARKER.spec()],
);

pub(crate) const OUTPUTS: &[PortSpec] = &[POSE.spec(), HEALTH.spec()];

/// The parameters, identical for the four kinds (`lambda` is used by `fcf_cf` only).
pub(crate) const PARAMS: &[ParamSpec] = &[
    ParamSpec::new("marker_id", ParamKind::Int { min: 0, max: 4095 }, "1")
        .default("0")
        .doc("id of the reference marker (origin of the fixed frame)"),
    ParamSpec::new(
        "q_cb",
        ParamKind::Vec3 {
            min: -2.0,
            max: 2.0,
        },
        "m",
    )
    .default("(0.0, 0.0, 0.0)")
    .doc("Q_cb: camera position relative to the centre of thrust, body frame FRD"),
    ParamSpec::new("lambda", ParamKind::Float { min: 0.0, max: 1.0 }, "1")
        .default("0.98")
        .doc("complementary weight λ of (4.6), per vision frame (fcf_cf only; ignored by the MF variants)"),
    ParamSpec::new(
        "hold_timeout",
        ParamKind::Float {
            min: 0.0,
            max: 60.0,
        },
        "s",
    )
    .default("0.5")
    .doc("after losing the marker for longer than this, valid = false; within it the last position is held"),
];

pub(crate) const RATES: RateSpec = RateSpec::Range { min: 1, max: 1000 };
pub(crate) const DEFAULT_RATE: u32 = 200;

/// `R_fixed_t = diag(1, −1, −1)`: thesis (levelled camera) axes into fixed axes.
pub fn r_fixed_thesis() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// Our `p_fixed` from the thesis's Q̂^f (marker relative to the centre of thrust in t
/// axes): `p_fixed = −R_fixed_t Q̂^f = (−Q̂_x, Q̂_y, Q̂_z)`.
pub fn p_fixed_from_q_hat(q_hat_f: &Vector3<f64>) -> Vector3<f64> {
    -(r_fixed_thesis() * q_hat_f)
}

/// R_xyz(Φ) exactly as printed in (4.9), Φ = (φ, θ, ψ).
pub fn r_xyz(phi: &Vector3<f64>) -> Matrix3<f64> {
    let (sf, cf) = libm::sincos(phi.x);
    let (st, ct) = libm::sincos(phi.y);
    let (sp, cp) = libm::sincos(phi.z);
    Matrix3::new(
        cf * cp,
        cf * sp * st + sf * ct,
        -cf * sp * ct + sf * st,
        -sf * cp,
        -sf * sp * st + cf * ct,
        sf * sp * ct + cf * st,
        sp,
        -cp * st,
        cp * ct,
    )
}

/// Φ = (φ, θ, ψ) with `r_xyz(Φ) = r` for a rotation matrix `r` (ψ in [−π/2, π/2]).
/// At the singularity ψ = ±π/2 (camera axis 90° off the marker) φ is set to 0.
pub fn euler_xyz(r: &Matrix3<f64>) -> Vector3<f64> {
    let psi = libm::asin(r[(2, 0)].clamp(-1.0, 1.0));
    let cpsi2 = r[(0, 0)] * r[(0, 0)] + r[(1, 0)] * r[(1, 0)];
    if cpsi2 < 1e-20 {
        // cψ = 0, sψ = ±1: R12 = sin(sψ θ + φ), R22 = cos(sψ θ + φ); take φ = 0.
        let s_psi = r[(2, 0)].signum();
        let theta = libm::atan2(s_psi * r[(0, 1)], r[(1, 1)]);
        return Vector3::new(0.0, theta, psi);
    }
    let phi = libm::atan2(-r[(1, 0)], r[(0, 0)]);
    let theta = libm::atan2(-r[(2, 1)], r[(2, 2)]);
    Vector3::new(phi, theta, psi)
}

/// The heading rotation of the 2-DOF gimbal (the thesis's R_z(ψ̂), 4.20): the camera is
/// level and turns with the drone about the **vertical** axis, which is y_cam, not the
/// optical axis z_cam about which (4.20) is printed. Following the mathematics this is
/// R_xyz(0, 0, ψ) of (4.9): `[[cψ, 0, −sψ], [0, 1, 0], [sψ, 0, cψ]]`.
pub fn r_heading_cam(psi: f64) -> Matrix3<f64> {
    r_xyz(&Vector3::new(0.0, 0.0, psi))
}

/// R_t_cam of a body-fixed forward camera from the Madgwick attitude (North = initial
/// heading towards the marker): `R_t_fixed · R_fixed_ned · R_ned_body · R_body_cam`.
pub fn r_thesis_cam_from_ned(q_ned_body: &UnitQuaternion<f64>) -> Matrix3<f64> {
    let r_fixed_body = q_fixed_body_from_ned(q_ned_body).to_rotation_matrix();
    r_fixed_thesis() * r_fixed_body.matrix() * r_cam_body().inverse().matrix()
}

/// Φ̂ of a body-fixed camera from the Madgwick attitude (4.5.3): `euler_xyz(R_t_cam)`.
pub fn phi_from_ned(q_ned_body: &UnitQuaternion<f64>) -> Vector3<f64> {
    euler_xyz(&r_thesis_cam_from_ned(q_ned_body))
}

/// Φ_k from the vision attitude of the marker (4.5): `R_t_cam = R_t_fixed · R_cam_marker^T`
/// (the marker frame has the fixed frame's axes).
pub fn phi_from_vision(q_cam_marker: &UnitQuaternion<f64>) -> Vector3<f64> {
    let r_fixed_cam = q_cam_marker.inverse().to_rotation_matrix();
    euler_xyz(&(r_fixed_thesis() * r_fixed_cam.matrix()))
}

/// The body attitude in the fixed frame of a body-fixed camera with angles Φ:
/// `R_fixed_body = R_fixed_t · R_xyz(Φ) · R_cam_body`.
pub fn q_fixed_body_from_phi(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    // a product of rotation matrices: orthonormal to rounding, no re-orthogonalisation needed
    let m = r_fixed_thesis() * r_xyz(phi) * r_cam_body().matrix();
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Ω of (4.6-4.7): rates of Φ = (φ, θ, ψ) for a camera turning at `omega_cam` (rad/s,
/// camera axes). With R_t_cam = Rz(α) Ry(β) Rx(γ), α = −φ, β = −ψ, γ = −θ, the ZYX
/// kinematics give γ̇ = ω_x + (ω_y sγ + ω_z cγ) tan β, β̇ = ω_y cγ − ω_z sγ,
/// α̇ = (ω_y sγ + ω_z cγ) / cos β. Near cos β = 0 the level mapping is used.
pub fn euler_rates(phi: &Vector3<f64>, omega_cam: &Vector3<f64>) -> Vector3<f64> {
    let (sg, cg) = libm::sincos(-phi.y);
    let (sb, cb) = libm::sincos(-phi.z);
    let (wx, wy, wz) = (omega_cam.x, omega_cam.y, omega_cam.z);
    if cb.abs() < 1e-6 {
        return Vector3::new(-wz, -wx, -wy);
    }
    let m = wy * sg + wz * cg;
    let gamma_dot = wx + m * sb / cb;
    let beta_dot = wy * cg - wz * sg;
    let alpha_dot = m / cb;
    Vector3::new(-alpha_dot, -gamma_dot, -beta_dot)
}

/// One prediction of (4.6): `Φ̂ + T Ω` with Ω from the body gyro (fixed camera).
pub fn cf_predict(phi_hat: &Vector3<f64>, gyro_body: &Vector3<f64>, t: f64) -> Vector3<f64> {
    let omega_cam = r_cam_body() * gyro_body;
    phi_hat + euler_rates(phi_hat, &omega_cam) * t
}

/// The blend of (4.6): `λ Φ̂_pred + (1 − λ) Φ_k`, angle differences wrapped to (−π, π].
pub fn cf_blend(phi_pred: &Vector3<f64>, phi_vision: &Vector3<f64>, lambda: f64) -> Vector3<f64> {
    let d = phi_pred - phi_vision;
    let d = Vector3::new(wrap_pi(d.x), wrap_pi(d.y), wrap_pi(d.z));
    let v = phi_vision + d * lambda;
    Vector3::new(wrap_pi(v.x), wrap_pi(v.y), wrap_pi(v.z))
}

/// What one of the four equations receives.
#[derive(Clone, Copy, Debug)]
pub struct LawInput {
    /// Q^c: the reference marker in the camera frame, m.
    pub q_c: Vector3<f64>,
    /// Q_cb in the axes of a body-fixed forward camera (`r_cam_body · q_cb`), m.
    pub q_cb_cam: Vector3<f64>,
    /// Φ̂ = (φ, θ, ψ) of a body-fixed camera (4.9 convention), rad.
    pub phi_hat: Vector3<f64>,
    /// ψ̂: heading ψ_fixed about the vertical, rad (2-DOF gimbal).
    pub psi_hat: f64,
}

/// An estimator equation: Q̂^f (marker relative to the centre of thrust, t axes).
pub type Law = fn(&LawInput) -> Vector3<f64>;

/// Where Φ̂ comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttitudeSource {
    /// Complementary filter of gyro and vision attitude (4.6, FCF-CF).
    Vision,
    /// The Madgwick filter's q_ned_body (FCF-MF, SCF-MF-*).
    Madgwick,
}

/// The parameters shared by the four kinds.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    pub marker_id: u32,
    /// Q_cb, body FRD, m.
    pub q_cb: Vector3<f64>,
    pub lambda: f64,
    /// s.
    pub hold_timeout: f64,
    /// Release period, s.
    pub period_s: f64,
}

impl Config {
    pub fn from_params(p: &Params, ctx: &BuildContext) -> Result<Self, ParamError> {
        let id = p.i64("marker_id")?;
        let marker_id =
            u32::try_from(id).map_err(|_| ParamError::new("marker_id", "must be >= 0"))?;
        Ok(Self {
            marker_id,
            q_cb: p.vec3("q_cb")?,
            lambda: p.f64("lambda")?,
            hold_timeout: p.f64("hold_timeout")?,
            period_s: ctx.period_s(),
        })
    }
}

/// The block running one estimator equation.
pub struct PositionEstimator {
    cfg: Config,
    law: Law,
    source: AttitudeSource,
    q_cb_cam: Vector3<f64>,
    /// Φ̂ (Vision: complementary state; Madgwick: from the latest attitude).
    phi_hat: Option<Vector3<f64>>,
    q_ned_body: Option<UnitQuaternion<f64>>,
    last_seen: Option<Tick>,
    pose: Pose,
}

impl PositionEstimator {
    pub fn new(cfg: Config, law: Law, source: AttitudeSource) -> Self {
        Self {
            q_cb_cam: r_cam_body() * cfg.q_cb,
            cfg,
            law,
            source,
            phi_hat: None,
            q_ned_body: None,
            last_seen: None,
            pose: Pose::default(),
        }
    }

    /// Builds the block for a kind (used by each kind's `build`).
    pub fn build(
        p: &Params,
        ctx: &BuildContext,
        law: Law,
        source: AttitudeSource,
    ) -> Result<Box<dyn Block>, ParamError> {
        Ok(Box::new(Self::new(
            Config::from_params(p, ctx)?,
            law,
            source,
        )))
    }

    fn sighting(&mut self, io: &mut Io<'_>) -> Option<MarkerPose> {
        let mut m = *io.fresh(MARKERS)?.find(self.cfg.marker_id)?;
        if m.p_marker_cam.iter().all(|v| v.is_finite())
            && finite_quat(&m.q_cam_marker)
            && m.p_marker_cam.norm() > 0.0
        {
            m.q_cam_marker = UnitQuaternion::new_normalize(m.q_cam_marker.into_inner());
            Some(m)
        } else {
            io.count(BAD_MARKER);
            None
        }
    }
}

fn finite_quat(q: &UnitQuaternion<f64>) -> bool {
    q.coords.iter().all(|v| v.is_finite()) && (q.coords.norm() - 1.0).abs() < 1e-3
}

impl Block for PositionEstimator {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let now = ctx.tick;
        let seen = self.sighting(io);

        match self.source {
            AttitudeSource::Vision => {
                if let Some(gyro) = io.fresh(IMU).map(|imu| imu.gyro) {
                    if gyro.iter().all(|v| v.is_finite()) {
                        if let Some(ph) = self.phi_hat {
                            self.phi_hat = Some(cf_predict(&ph, &gyro, self.cfg.period_s));
                        }
                    } else {
                        io.count(BAD_GYRO);
                    }
                }
                if let Some(m) = &seen {
                    let phi_v = phi_from_vision(&m.q_cam_marker);
                    self.phi_hat = Some(match self.phi_hat {
                        Some(pred) => cf_blend(&pred, &phi_v, self.cfg.lambda),
                        None => phi_v,
                    });
                }
            }
            AttitudeSource::Madgwick => {
                if let Some(q) = io.fresh(ATTITUDE).map(|att| att.q) {
                    if finite_quat(&q) {
                        let q = UnitQuaternion::new_normalize(q.into_inner());
                        self.q_ned_body = Some(q);
                        self.phi_hat = Some(phi_from_ned(&q));
                    } else {
                        io.count(BAD_ATTITUDE);
                    }
                }
            }
        }

        if let Some(phi_hat) = self.phi_hat {
            let q_fixed_body = match (self.source, self.q_ned_body) {
                (AttitudeSource::Madgwick, Some(q)) => q_fixed_body_from_ned(&q),
                _ => q_fixed_body_from_phi(&phi_hat),
            };
            let psi_hat = heading_fixed(&q_fixed_body);
            self.pose.q_fixed_body = q_fixed_body;
            self.pose.psi = psi_hat;
            if let Some(m) = &seen {
                let q_hat_f = (self.law)(&LawInput {
                    q_c: m.p_marker_cam,
                    q_cb_cam: self.q_cb_cam,
                    phi_hat,
                    psi_hat,
                });
                let p = p_fixed_from_q_hat(&q_hat_f);
                if p.iter().all(|v| v.is_finite()) {
                    self.pose.p_fixed = p;
                    self.last_seen = Some(now);
                }
            }
        }

        self.pose.v_fixed = Vector3::zeros();
        // an input whose producer stopped (`Io::is_stale`: its process died, its device
        // went silent) invalidates the pose at once: the controller holds
        let stale = io.is_stale(MARKERS)
            || io.is_stale(IMU)
            || (self.source == AttitudeSource::Madgwick && io.is_stale(ATTITUDE));
        self.pose.valid = !stale
            && match self.last_seen {
                Some(t) if self.phi_hat.is_some() => {
                    let age = now.saturating_sub(t) as f64 / ctx.base_hz as f64;
                    age <= self.cfg.hold_timeout
                }
                _ => false,
            };
        io.write(POSE, self.pose);
    }
}

/// Test support: drive a block through `step` outside an executor, and the geometry of a
/// camera seeing the marker in each gimbal mode.
#[cfg(test)]
pub(crate) mod testkit {
    use super::*;
    use dart_framework::BlockSpec;
    use dart_framework::msg::frames::{r_fixed_ned, rot_heading};
    use dart_framework::msg::{AnySlot, Message, Slot};
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::SeedableRng;

    /// Drives one block release by release; inputs are published at the release tick.
    pub struct Harness {
        spec: BlockSpec,
        pub block: Box<dyn Block>,
        inputs: Vec<Box<dyn AnySlot>>,
        outputs: Vec<Box<dyn AnySlot>>,
        pub base_hz: u64,
        pub rate_hz: u32,
        pub k: u64,
        rng: ChaCha8Rng,
    }

    impl Harness {
        pub fn new(spec: &BlockSpec, params: &[(&str, &str)], rate_hz: u32) -> Self {
            let p = Params::resolve(spec.params, params).unwrap();
            let base_hz = 6600;
            let bc = BuildContext {
                name: "test".into(),
                rate_hz,
                base_hz,
            };
            Self {
                spec: *spec,
                block: (spec.build)(&p, &bc).unwrap(),
                inputs: spec.inputs.iter().map(|s| s.msg.new_slot()).collect(),
                outputs: spec.outputs.iter().map(|s| s.msg.new_slot()).collect(),
                base_hz,
                rate_hz,
                k: 0,
                rng: ChaCha8Rng::seed_from_u64(1),
            }
        }

        pub fn tick(&self) -> Tick {
            self.k * (self.base_hz / u64::from(self.rate_hz))
        }

        /// Publishes `v` on input `index` at the coming release.
        pub fn put<T: Message>(&mut self, index: usize, v: T) {
            let t = self.tick();
            let s = self.inputs[index]
                .as_any_mut()
                .downcast_mut::<Slot<T>>()
                .unwrap();
            s.value = v;
            s.tick = Some(t);
        }

        /// Runs one release and returns output `index`.
        pub fn step<T: Message>(&mut self, index: usize) -> T {
            let tick = self.tick();
            let prev = self
                .k
                .checked_sub(1)
                .map(|k| k * (self.base_hz / u64::from(self.rate_hz)));
            let ins: Vec<Option<&dyn AnySlot>> = self.inputs.iter().map(|s| Some(&**s)).collect();
            let mut stop = None;
            {
                let mut io = Io::new(&self.spec, &ins, &mut self.outputs, prev);
                let mut ctx = Context::new(
                    tick,
                    self.k,
                    self.base_hz,
                    self.rate_hz,
                    &mut self.rng,
                    &mut stop,
                );
                self.block.step(&mut io, &mut ctx);
                assert_eq!(io.fault(), None);
            }
            self.k += 1;
            self.output(index)
        }

        /// Output `index` as written by the last release.
        pub fn output<T: Message>(&self, index: usize) -> T {
            self.outputs[index]
                .as_any()
                .downcast_ref::<Slot<T>>()
                .unwrap()
                .value
        }
    }

    /// How the camera is carried.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub enum Gimbal {
        /// Body-fixed forward camera (DART-1.0): R_body_cam = r_cam_body⁻¹.
        Fixed,
        /// Levelled in roll and pitch, following the heading (DART-1.1).
        TwoDof,
        /// Fully stabilised, looking at the marker along −z_fixed (DART-1.2).
        ThreeDof,
    }

    /// Attitude q_ned_body from roll, pitch, yaw (FRD, ZYX) where yaw is measured from
    /// North = the direction facing the marker.
    pub fn q_ned(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }

    /// R_fixed_cam of the camera in each mode for a body attitude q_ned_body.
    pub fn r_fixed_cam(q_ned_body: &UnitQuaternion<f64>, g: Gimbal) -> Matrix3<f64> {
        let q_fb = q_fixed_body_from_ned(q_ned_body);
        let level_cam = r_fixed_thesis(); // camera of a level drone facing the marker
        match g {
            Gimbal::Fixed => *q_fb.to_rotation_matrix().matrix() * r_cam_body().inverse().matrix(),
            Gimbal::TwoDof => {
                *rot_heading(heading_fixed(&q_fb))
                    .to_rotation_matrix()
                    .matrix()
                    * level_cam
            }
            Gimbal::ThreeDof => level_cam,
        }
    }

    /// What the camera sees of the marker (at the fixed origin, axes of the fixed frame)
    /// from a drone with centre of thrust at `p_fixed`, attitude `q_ned_body`, camera at
    /// `q_cb` (body FRD) from the centre of thrust.
    pub fn view(
        id: u32,
        p_fixed: Vector3<f64>,
        q_ned_body: &UnitQuaternion<f64>,
        q_cb: Vector3<f64>,
        g: Gimbal,
    ) -> MarkerDetections {
        let r_fb = q_fixed_body_from_ned(q_ned_body).to_rotation_matrix();
        let r_fc = r_fixed_cam(q_ned_body, g);
        let cam = p_fixed + r_fb * q_cb;
        let r_cf = r_fc.transpose();
        let mut d = MarkerDetections::default();
        d.push(MarkerPose {
            id,
            p_marker_cam: r_cf * (-cam),
            q_cam_marker: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r_cf)),
        });
        d
    }

    /// Attitude and pose cases: (p_fixed, roll, pitch, yaw from North) — the marker stays
    /// in front of the drone.
    pub const CASES: [([f64; 3], f64, f64, f64); 6] = [
        ([0.0, 0.0, 4.0], 0.0, 0.0, 0.0),
        ([0.5, 1.2, 3.0], 0.1, -0.15, 0.2),
        ([-1.0, -0.3, 2.5], -0.25, 0.2, -0.4),
        ([0.2, 2.0, 6.0], 0.3, 0.3, 0.6),
        ([1.5, 0.5, 1.5], -0.05, -0.35, -0.7),
        ([-0.4, 1.0, 4.0], 0.0, 0.0, 0.5),
    ];

    /// One release of `spec` fed with the true attitude and the view of mode `g`.
    pub fn estimate(
        spec: &dart_framework::BlockSpec,
        g: Gimbal,
        p_fixed: Vector3<f64>,
        q_ned_body: &UnitQuaternion<f64>,
        q_cb: Vector3<f64>,
    ) -> Pose {
        let text = format!("({:?}, {:?}, {:?})", q_cb.x, q_cb.y, q_cb.z);
        let mut h = Harness::new(spec, &[("q_cb", &text)], 200);
        h.put(0, ImuSample::default());
        h.put(1, Attitude { q: *q_ned_body });
        h.put(2, view(0, p_fixed, q_ned_body, q_cb, g));
        h.step::<Pose>(0)
    }

    /// Largest position error of `spec` over [`CASES`] in mode `g` with offset `q_cb`.
    pub fn worst_error(spec: &dart_framework::BlockSpec, g: Gimbal, q_cb: Vector3<f64>) -> f64 {
        CASES
            .iter()
            .map(|(p, r, pi, y)| {
                let p = Vector3::from(*p);
                let q = q_ned(*r, *pi, *y);
                let out = estimate(spec, g, p, &q, q_cb);
                assert!(out.valid);
                (out.p_fixed - p).norm()
            })
            .fold(0.0, f64::max)
    }

    /// The offset used by the geometry tests: camera 8 cm forward, 2 cm right, 5 cm down.
    pub fn q_cb_test() -> Vector3<f64> {
        Vector3::new(0.08, 0.02, 0.05)
    }

    #[test]
    fn r_fixed_ned_matches_level_heading() {
        // sanity: the level drone facing the marker has its camera along t axes
        let r = r_thesis_cam_from_ned(&UnitQuaternion::identity());
        assert!((r - Matrix3::identity()).norm() < 1e-15);
        let _ = r_fixed_ned();
    }
}

#[cfg(test)]
mod tests {
    use super::testkit::*;
    use super::*;
    use dart_framework::msg::frames::rot_heading;

    fn rx(a: f64) -> Matrix3<f64> {
        *Rotation3::from_axis_angle(&Vector3::x_axis(), a).matrix()
    }
    fn ry(a: f64) -> Matrix3<f64> {
        *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix()
    }
    fn rz(a: f64) -> Matrix3<f64> {
        *Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix()
    }

    const ANGLES: [(f64, f64, f64); 6] = [
        (0.0, 0.0, 0.0),
        (0.3, -0.2, 0.5),
        (-0.7, 0.4, -1.2),
        (1.0, 1.1, 0.2),
        (-2.5, -0.9, 1.4),
        (3.0, 0.1, -0.05),
    ];

    #[test]
    fn each_estimator_is_exact_only_in_its_gimbal_mode() {
        // rows: estimator, columns: camera mount; worst error over CASES with q_cb_test()
        let kinds = [
            (&crate::fcf_cf::SPEC, Gimbal::Fixed),
            (&crate::fcf_mf::SPEC, Gimbal::Fixed),
            (&crate::scf_mf_2dof::SPEC, Gimbal::TwoDof),
            (&crate::scf_mf_3dof::SPEC, Gimbal::ThreeDof),
        ];
        for (spec, own) in kinds {
            let mut row = Vec::new();
            for g in [Gimbal::Fixed, Gimbal::TwoDof, Gimbal::ThreeDof] {
                let e = worst_error(spec, g, q_cb_test());
                row.push(e);
                if g == own {
                    assert!(e < 1e-9, "{} in {g:?}: {e}", spec.kind);
                } else if spec.kind == "fcf_cf" {
                    // FCF-CF takes the camera attitude from vision, so Q^c is right with any
                    // mount; only the offset term R_xyz(Φ̂) Q_cb misses the body's tilt
                    assert!(e > 1e-3 && e < q_cb_test().norm() * 2.0, "{g:?}: {e}");
                } else {
                    assert!(e > 0.1, "{} in {g:?}: {e}", spec.kind);
                }
            }
            eprintln!(
                "{:12} fixed {:.3e}  2dof {:.3e}  3dof {:.3e}",
                spec.kind, row[0], row[1], row[2]
            );
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Garbage on every input never panics and never puts a non-finite number out.
        #[test]
        fn garbage_never_panics(vals in proptest::collection::vec(
            proptest::prop_oneof![
                proptest::num::f64::ANY,
                -10.0..10.0f64,
            ], 15 * 20), ids in proptest::collection::vec(0u32..3, 20)) {
            use dart_framework::msg::{Attitude, ImuSample, MarkerDetections, MarkerPose, Pose};
            use dart_framework::msg::LatencyFilterStatus;
            use nalgebra::Quaternion;
            for spec in [&crate::fcf_cf::SPEC, &crate::fcf_mf::SPEC, &crate::scf_mf_2dof::SPEC,
                         &crate::scf_mf_3dof::SPEC, &crate::latency_filter::SPEC] {
                let params: &[(&str, &str)] =
                    if spec.kind == "latency_filter" { &[("calib_samples", "3")] } else { &[] };
                let mut h = Harness::new(spec, params, 200);
                for (k, v) in vals.chunks(15).enumerate() {
                    let v3 = |i: usize| Vector3::new(v[i], v[i + 1], v[i + 2]);
                    let q = UnitQuaternion::new_unchecked(Quaternion::new(v[6], v[7], v[8], v[9]));
                    h.put(0, ImuSample { gyro: v3(0), accel: v3(3) });
                    h.put(1, Attitude { q });
                    if spec.kind == "latency_filter" {
                        h.put(2, Pose { p_fixed: v3(10), valid: v[13] > 0.0, ..Default::default() });
                        let p = h.step::<Pose>(0);
                        let _ = h.output::<LatencyFilterStatus>(1);
                        proptest::prop_assert!(p.p_fixed.iter().all(|c| c.is_finite()), "{:?}", p);
                    } else {
                        let mut d = MarkerDetections::default();
                        d.push(MarkerPose { id: ids[k], p_marker_cam: v3(10), q_cam_marker: q });
                        d.count = (v[14].abs() as u32).min(9);
                        h.put(2, d);
                        let p = h.step::<Pose>(0);
                        proptest::prop_assert!(p.p_fixed.iter().all(|c| c.is_finite()), "{:?}", p);
                        proptest::prop_assert!(p.psi.is_finite());
                    }
                }
            }
        }
    }

    #[test]
    fn the_four_kinds_swap_by_kind_alone() {
        let specs = [
            crate::fcf_cf::SPEC,
            crate::fcf_mf::SPEC,
            crate::scf_mf_2dof::SPEC,
            crate::scf_mf_3dof::SPEC,
        ];
        let ports = |s: &dart_framework::BlockSpec| -> Vec<(&str, &str, bool)> {
            s.inputs
                .iter()
                .chain(s.outputs)
                .map(|p| (p.name, p.msg.name, p.required))
                .collect()
        };
        let params = |s: &dart_framework::BlockSpec| -> Vec<(&str, Option<&str>)> {
            s.params.iter().map(|p| (p.name, p.default)).collect()
        };
        for s in &specs[1..] {
            assert_eq!(ports(s), ports(&specs[0]), "{}", s.kind);
            assert_eq!(params(s), params(&specs[0]), "{}", s.kind);
        }
        assert_eq!(
            ports(&specs[0]),
            vec![
                ("imu", "ImuSample", true),
                ("attitude", "Attitude", false),
                ("markers", "MarkerDetections", true),
                ("pose", "Pose", false),
                ("health", "Health", false),
            ]
        );
    }

    #[test]
    fn r_xyz_is_the_printed_product_of_axis_rotations() {
        // (4.9) = Rz(−φ) Ry(−ψ) Rx(−θ): checked entry by entry against nalgebra's rotations
        for (f, t, p) in ANGLES {
            let r = r_xyz(&Vector3::new(f, t, p));
            let m = rz(-f) * ry(-p) * rx(-t);
            assert!((r - m).norm() < 1e-14, "{f} {t} {p}");
            assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-14);
            assert!((r.determinant() - 1.0).abs() < 1e-14);
        }
        // a hand value: φ = 90° alone maps x to −y
        let r = r_xyz(&Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0));
        assert!((r * Vector3::x() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn euler_xyz_round_trips() {
        for (f, t, p) in ANGLES {
            let phi = Vector3::new(f, t, p);
            let back = euler_xyz(&r_xyz(&phi));
            assert!((back - phi).norm() < 1e-12, "{phi:?} -> {back:?}");
        }
        // the singular case still reconstructs the matrix
        for s in [1.0, -1.0] {
            let r = r_xyz(&Vector3::new(0.4, -0.3, s * std::f64::consts::FRAC_PI_2));
            assert!((r_xyz(&euler_xyz(&r)) - r).norm() < 1e-12);
        }
    }

    #[test]
    fn thesis_angles_are_negated_drone_angles_at_level() {
        // roll (right side down) is −φ, pitch (nose up) −θ, heading ψ_fixed = ψ
        let phi = phi_from_ned(&q_ned(0.2, 0.0, 0.0));
        assert!(
            (phi - Vector3::new(-0.2, 0.0, 0.0)).norm() < 1e-12,
            "{phi:?}"
        );
        let phi = phi_from_ned(&q_ned(0.0, 0.3, 0.0));
        assert!(
            (phi - Vector3::new(0.0, -0.3, 0.0)).norm() < 1e-12,
            "{phi:?}"
        );
        // yaw nose-right (FRD) is a negative heading ψ_fixed
        let q = q_ned(0.0, 0.0, 0.4);
        let phi = phi_from_ned(&q);
        assert!(
            (phi - Vector3::new(0.0, 0.0, -0.4)).norm() < 1e-12,
            "{phi:?}"
        );
        assert!((heading_fixed(&q_fixed_body_from_ned(&q)) + 0.4).abs() < 1e-12);
        // q_fixed_body_from_phi inverts it
        for (r, p, y) in [(0.1, -0.2, 0.3), (-0.4, 0.3, -1.0)] {
            let q = q_ned(r, p, y);
            let a = q_fixed_body_from_phi(&phi_from_ned(&q));
            assert!(a.angle_to(&q_fixed_body_from_ned(&q)) < 1e-12);
        }
    }

    #[test]
    fn vision_attitude_of_a_fixed_camera_equals_the_madgwick_one() {
        for (r, p, y) in [(0.1, -0.2, 0.3), (-0.4, 0.3, -1.0), (0.0, 0.0, 0.0)] {
            let q = q_ned(r, p, y);
            let d = view(
                0,
                Vector3::new(0.3, 1.0, 4.0),
                &q,
                Vector3::zeros(),
                Gimbal::Fixed,
            );
            let phi_v = phi_from_vision(&d.markers[0].q_cam_marker);
            assert!((phi_v - phi_from_ned(&q)).norm() < 1e-12);
        }
    }

    #[test]
    fn heading_rotation_turns_about_the_vertical_camera_axis() {
        // a level camera turned by heading ψ: R_t_cam equals r_heading_cam(ψ)
        for psi in [-1.0, 0.3, 2.0] {
            let r_t_cam = r_fixed_thesis()
                * rot_heading(psi).to_rotation_matrix().matrix()
                * r_fixed_thesis();
            assert!((r_t_cam - r_heading_cam(psi)).norm() < 1e-14);
            // y_cam (down) is fixed by it; (4.20) as printed would move it
            assert!((r_heading_cam(psi) * Vector3::y() - Vector3::y()).norm() < 1e-15);
        }
    }

    #[test]
    fn euler_rates_match_numerical_differentiation() {
        // R_t_cam(t + dt) = R_t_cam(t) · exp([ω]× dt): d/dt of euler_xyz equals euler_rates
        let dt = 1e-6;
        for (f, t, p) in [(0.2, -0.3, 0.4), (-1.0, 0.5, -0.7), (0.0, 0.0, 0.0)] {
            let phi = Vector3::new(f, t, p);
            let w = Vector3::new(0.3, -0.8, 1.1);
            let r = r_xyz(&phi);
            let r2 = r * Rotation3::new(w * dt).matrix();
            let num = (euler_xyz(&r2) - phi) / dt;
            let ana = euler_rates(&phi, &w);
            assert!((num - ana).norm() < 1e-5, "{num:?} vs {ana:?}");
        }
    }

    #[test]
    fn complementary_filter_is_4_6() {
        let a = Vector3::new(0.1, 0.2, 0.3);
        let b = Vector3::new(0.2, 0.0, -0.1);
        let v = cf_blend(&a, &b, 0.75);
        assert!((v - (a * 0.75 + b * 0.25)).norm() < 1e-15);
        // wrapping: 3.1 and −3.1 blend through π, not through 0
        let v = cf_blend(
            &Vector3::new(0.0, 0.0, 3.1),
            &Vector3::new(0.0, 0.0, -3.1),
            0.5,
        );
        assert!((v.z.abs() - std::f64::consts::PI).abs() < 1e-12, "{v:?}");
        // level prediction: Ω = (−ω_z^c, −ω_x^c, −ω_y^c) = (−roll rate, −pitch rate, −yaw rate)
        let g = Vector3::new(0.1, 0.2, 0.3); // body p, q, r
        let p = cf_predict(&Vector3::zeros(), &g, 0.01);
        assert!((p - Vector3::new(-0.001, -0.002, -0.003)).norm() < 1e-15);
    }
}
