//! `t265`: the Intel RealSense T265 tracking camera of DART-2.x (thesis 3.4.1, 5.1):
//! pose and velocity at 200 Hz with 5-6 ms latency and sub-centimetre precision.
//! It reports the pose of the centre of thrust in the fixed frame (the mission
//! origin of chapter 5 = the simulator's world frame), as a `Pose` with valid = true.
//!
//! ```text
//! d_k+1   = d_k + σ_rw √Δt n_k                  position drift (random walk), Δt = 1/fps
//! ψd_k+1  = ψd_k + σ_ψ √Δt m_k                  heading drift about +y_fixed
//! p_meas  = p + d + σ_p w                       white noise per axis
//! v_meas  = v + σ_v w'
//! q_meas  = R_y(ψd) · q_fixed_body · exp(σ_q w'')
//! psi     = heading_fixed(q_meas)
//! ```
//!
//! Defaults (assumed, "sub-centimetre" of 3.4.1): σ_p 1 mm, σ_rw 0.5 mm/√s (5 mm
//! after 100 s), σ_v 5 mm/s, σ_q 1 mrad, σ_ψ 0.1 mrad/√s. Latency: like
//! `marker_camera`, samples are captured every rate/`fps` releases and published
//! `latency` after capture through a fixed ring; the latency must be a whole number
//! of block periods: the default 5 ms is one period at 200 Hz; 6 ms needs a 1000 Hz
//! block with fps 200.
//!
//! Ports: in `state` ([`BodyState`]); out `pose` ([`Pose`]: `pose.p_fixed.x`, ...,
//! `pose.psi`, `pose.valid`).
//!
//! Safe behaviour: a non-finite state skips the sample (counted in `rejected`).
//!
//! Faults (parameter `faults`, [`crate::fault`], docs/faults.md), on samples captured in
//! the window: `jump` offsets the reported position by `value` m (default (0.3, 0, 0.3):
//! a relocalisation jump of the visual-inertial map; a window without `duration` keeps
//! the offset, as the T265 keeps its new map), `lost` reports `valid = false` (tracking
//! confidence 0) with the pose frozen at the last valid sample, as the librealsense
//! pose stream does when tracking is lost.

use super::delay::{DelayLine, latency_periods};
use super::fault::Schedule;
use super::{finite_state, gauss, gauss3};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::{heading_fixed, rot_heading};
use dart_framework::msg::{BodyState, Health, Pose};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{UnitQuaternion, Vector3};

const STATE: In<BodyState> = In::new(0, "state", "Plant truth").required();
const POSE: Out<Pose> = Out::new(0, "pose", "Pose, fixed frame, valid = true");
const REJECTED: Counter = Counter::new(0, "rejected", "samples skipped: the state was not finite");
const HEALTH: Out<Health> = Out::health(1, &[REJECTED.spec()]);

const fn float(
    name: &'static str,
    max: f64,
    default: &'static str,
    unit: &'static str,
    doc: &'static str,
) -> ParamSpec {
    ParamSpec::new(name, ParamKind::Float { min: 0.0, max }, unit)
        .default(default)
        .doc(doc)
}

pub const SPEC: BlockSpec = BlockSpec {
    kind: "t265",
    doc: "Simulated RealSense T265: pose of the centre of thrust in the fixed frame at 200 Hz, \
          5 ms latency, white noise plus random-walk drift (3.4.1).",
    inputs: &[STATE.spec()],
    outputs: &[POSE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "fps",
            ParamKind::Int {
                min: 1,
                max: 10_000,
            },
            "Hz",
        )
        .default("200")
        .doc("sample rate; the block rate must be a multiple"),
        float(
            "latency",
            1.0,
            "0.005",
            "s",
            "capture to publication (a whole number of block periods)",
        ),
        float(
            "noise_pos",
            1.0,
            "1.0e-3",
            "m",
            "white position noise std per axis",
        ),
        float(
            "drift_pos",
            1.0,
            "5.0e-4",
            "m/sqrt(s)",
            "position random walk",
        ),
        float(
            "noise_vel",
            10.0,
            "5.0e-3",
            "m/s",
            "white velocity noise std per axis",
        ),
        float(
            "noise_att",
            1.0,
            "1.0e-3",
            "rad",
            "white attitude noise std per axis",
        ),
        float(
            "drift_psi",
            1.0,
            "1.0e-4",
            "rad/sqrt(s)",
            "heading random walk",
        ),
        super::fault::param("fault windows (docs/faults.md): jump (value m, fixed frame), lost"),
    ],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 200,
    build,
    portable: true,
};

/// Noise parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct T265Config {
    pub noise_pos: f64,
    pub drift_pos: f64,
    pub noise_vel: f64,
    pub noise_att: f64,
    pub drift_psi: f64,
}

/// Fault kinds of the T265 (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum T265Fault {
    Jump,
    Lost,
}

const FAULT_KINDS: &[(&str, T265Fault, Vector3<f64>)] = &[
    ("jump", T265Fault::Jump, Vector3::new(0.3, 0.0, 0.3)),
    ("lost", T265Fault::Lost, Vector3::new(0.0, 0.0, 0.0)),
];

/// The simulated tracking camera.
pub struct T265 {
    pub cfg: T265Config,
    /// Sample period 1/fps, s.
    dt: f64,
    decimation: u64,
    latency_ticks: u64,
    period_ticks: u64,
    pub drift: Vector3<f64>,
    pub drift_psi: f64,
    ring: DelayLine<Pose>,
    pub rejected: u64,
    /// Fault windows.
    pub faults: Schedule<T265Fault>,
    /// The last valid pose reported (frozen while tracking is lost).
    last_valid: Option<Pose>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let fps = p.u32("fps")?;
    if !ctx.rate_hz.is_multiple_of(fps) {
        return Err(ParamError::new(
            "fps",
            format!(
                "the block rate {} Hz is not a multiple of {fps}",
                ctx.rate_hz
            ),
        ));
    }
    let n = latency_periods(p.f64("latency")?, ctx.rate_hz)
        .map_err(|e| ParamError::new("latency", e))?;
    let cfg = T265Config {
        noise_pos: p.f64("noise_pos")?,
        drift_pos: p.f64("drift_pos")?,
        noise_vel: p.f64("noise_vel")?,
        noise_att: p.f64("noise_att")?,
        drift_psi: p.f64("drift_psi")?,
    };
    let mut t = T265::new(
        cfg,
        fps,
        u64::from(ctx.rate_hz / fps),
        n,
        ctx.base_hz / u64::from(ctx.rate_hz),
    );
    t.faults = Schedule::from_params(p, ctx, FAULT_KINDS)?;
    Ok(Box::new(t))
}

impl T265 {
    pub fn new(
        cfg: T265Config,
        fps: u32,
        decimation: u64,
        latency_periods: u64,
        period_ticks: u64,
    ) -> Self {
        Self {
            cfg,
            dt: 1.0 / f64::from(fps.max(1)),
            decimation: decimation.max(1),
            latency_ticks: latency_periods * period_ticks,
            period_ticks,
            drift: Vector3::zeros(),
            drift_psi: 0.0,
            ring: DelayLine::new((latency_periods / decimation.max(1) + 2) as usize),
            rejected: 0,
            faults: Schedule::default(),
            last_valid: None,
        }
    }

    /// A sample captured at `tick` with the jump and tracking-loss faults applied.
    pub fn faulted(&mut self, mut m: Pose, tick: u64) -> Pose {
        if let Some(w) = self.faults.active(T265Fault::Jump, tick) {
            m.p_fixed += w.value;
        }
        if self.faults.active(T265Fault::Lost, tick).is_some() {
            return Pose {
                valid: false,
                ..self.last_valid.unwrap_or(m)
            };
        }
        self.last_valid = Some(m);
        m
    }

    /// One measurement of the truth `s` (advances the drifts).
    pub fn measure(&mut self, s: &BodyState, rng: &mut impl rand::Rng) -> Pose {
        let c = self.cfg;
        let sq = self.dt.sqrt();
        self.drift += gauss3(rng) * (c.drift_pos * sq);
        self.drift_psi += gauss(rng) * (c.drift_psi * sq);
        let q = rot_heading(self.drift_psi)
            * s.q_fixed_body
            * UnitQuaternion::from_scaled_axis(gauss3(rng) * c.noise_att);
        Pose {
            p_fixed: s.p_fixed + self.drift + gauss3(rng) * c.noise_pos,
            v_fixed: s.v_fixed + gauss3(rng) * c.noise_vel,
            q_fixed_body: q,
            psi: heading_fixed(&q),
            valid: true,
        }
    }

    /// One release (see `marker_camera::MarkerCamera::release`).
    pub fn release(
        &mut self,
        s: Option<&BodyState>,
        tick: u64,
        k: u64,
        rng: &mut impl rand::Rng,
    ) -> Option<Pose> {
        if k.is_multiple_of(self.decimation) {
            match s {
                Some(s) if finite_state(s) => {
                    let m = self.measure(s, rng);
                    let m = self.faulted(m, tick);
                    self.ring.push(tick + self.latency_ticks, m);
                }
                Some(_) => self.rejected += 1,
                None => {}
            }
        }
        self.ring.pop_due(tick + self.period_ticks).map(|(_, p)| p)
    }
}

impl Block for T265 {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let s = io.read(STATE).copied();
        if let Some(p) = self.release(s.as_ref(), ctx.tick, ctx.k, ctx.rng) {
            io.write(POSE, p);
        }
        io.count_to(REJECTED, self.rejected);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::msg::frames::q_fixed_body_level;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn truth() -> BodyState {
        BodyState {
            p_fixed: Vector3::new(1.0, 2.0, 3.0),
            v_fixed: Vector3::new(0.1, 0.0, -0.2),
            q_fixed_body: q_fixed_body_level(0.4),
            ..Default::default()
        }
    }

    #[test]
    fn noiseless_is_the_truth() {
        let mut t = T265::new(T265Config::default(), 200, 1, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let p = t.measure(&truth(), &mut rng);
        assert_eq!(p.p_fixed, truth().p_fixed);
        assert!((p.psi - 0.4).abs() < 1e-12 && p.valid);
    }

    #[test]
    fn white_noise_and_drift_statistics() {
        let cfg = T265Config {
            noise_pos: 1e-3,
            ..Default::default()
        };
        let mut t = T265::new(cfg, 200, 1, 1, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 40_000;
        let var: f64 = (0..n)
            .map(|_| {
                let e = t.measure(&truth(), &mut rng).p_fixed.y - 2.0;
                e * e
            })
            .sum::<f64>()
            / f64::from(n);
        assert!((var.sqrt() / 1e-3 - 1.0).abs() < 0.02, "{}", var.sqrt());
        // drift: after T seconds the walk has std drift * sqrt(T); over many chains
        let cfg = T265Config {
            drift_pos: 5e-4,
            ..Default::default()
        };
        let chains = 2000;
        let mut acc = 0.0;
        for _ in 0..chains {
            let mut t = T265::new(cfg, 200, 1, 1, 1);
            for _ in 0..200 {
                t.measure(&truth(), &mut rng);
            }
            acc += t.drift.x * t.drift.x;
        }
        let sd = (acc / f64::from(chains)).sqrt();
        assert!((sd / 5e-4 - 1.0).abs() < 0.05, "{sd}"); // 1 s of walk
    }

    #[test]
    fn latency_in_ticks() {
        // 1000 Hz block (base 1000 ticks/s), fps 200, 6 ms latency
        let mut t = T265::new(T265Config::default(), 200, 5, 6, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut n = 0;
        for k in 0..100u64 {
            if let Some(_p) = t.release(Some(&truth()), k, k, &mut rng) {
                // published at k + 1 = capture + 6: captures at multiples of 5
                assert_eq!((k + 1 - 6) % 5, 0);
                n += 1;
            }
        }
        assert_eq!(n, 19); // captures 0, 5, ..., 90 are out by tick 100
    }

    #[test]
    fn same_seed_same_bits() {
        let cfg = T265Config {
            noise_pos: 1e-3,
            drift_pos: 5e-4,
            noise_vel: 5e-3,
            noise_att: 1e-3,
            drift_psi: 1e-4,
        };
        let (mut a, mut b) = (T265::new(cfg, 200, 1, 1, 1), T265::new(cfg, 200, 1, 1, 1));
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(8));
        for _ in 0..500 {
            assert_eq!(a.measure(&truth(), &mut ra), b.measure(&truth(), &mut rb));
        }
        let mut bad = truth();
        bad.v_fixed.z = f64::NAN;
        assert!(a.release(Some(&bad), 0, 0, &mut ra).is_none());
        assert_eq!(a.rejected, 1);
    }

    #[test]
    fn jump_and_tracking_loss_in_their_windows() {
        let specs: Vec<crate::fault::FaultSpec> = ron::from_str(
            "[(kind: \"jump\", at: 0.1, duration: 0.1), (kind: \"lost\", at: 0.3, duration: 0.05)]",
        )
        .unwrap();
        let cfg = T265Config::default(); // noiseless
        let mut t = T265::new(cfg, 100, 1, 1, 1);
        t.faults = Schedule::new(&specs, 100, FAULT_KINDS).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut s = truth();
        for k in 0..50u64 {
            s.p_fixed.x = 1.0 + 0.01 * k as f64;
            let p = t.release(Some(&s), k, k, &mut rng).unwrap();
            match k {
                10..20 => assert_eq!(p.p_fixed, s.p_fixed + Vector3::new(0.3, 0.0, 0.3)),
                30..35 => {
                    assert!(!p.valid, "{k}");
                    assert_eq!(
                        p.p_fixed.x,
                        1.0 + 0.01 * 29.0,
                        "frozen at the last valid sample"
                    );
                }
                _ => assert!(p.valid && p.p_fixed == s.p_fixed, "{k}"),
            }
        }
    }
}
