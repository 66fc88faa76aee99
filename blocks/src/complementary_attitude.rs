//! `complementary_attitude`: the complementary filter of FCF-CF (4.5.1), fusing the gyro
//! with the vision attitude of the reference marker:
//!
//! ```text
//! Φ̂_{k+1} = λ (Φ̂_k + T Ω_k) + (1 − λ) Φ_k          (4.6),  Ω_k = [ω_x, ω_y, ω_z]ᵀ (4.7)
//! ```
//!
//! Φ = [φ, θ, ψ] (4.5) is the attitude of the marker with respect to the camera, in the
//! convention of [`crate::camera_model`]: `R_xyz(Φ)` of (4.9) = R_m′_cam, the rotation
//! from the camera frame to the camera-like marker frame m′ (marker frame turned by π
//! about its x), so Φ = 0 when the camera squarely faces the marker; φ turns about the
//! optical axis, θ about camera x, ψ about camera y (vertical).
//!
//! # The gyro term T Ω_k, made exact
//!
//! The thesis adds body rates to Euler angles, which is right only for small angles and
//! only once the gyro axes are matched to the angles. We keep the form of (4.6) but compute
//! the gyro prediction Φ̂_k + T Ω_k exactly: the camera turns with the body,
//! ω_cam = R_cam_body ω_body (x_cam = y_b, y_cam = z_b, z_cam = x_b), so
//! `R_m′_cam(k+1) = R_xyz(Φ̂_k) · exp([ω_cam]× T)` and the prediction is the Φ of that
//! matrix. To first order this is Φ̂_k + T (−ω_x, −ω_y, −ω_z)_body: the marker seen from
//! the camera turns opposite to the body (e.g. a body roll rate ω_x > 0 decreases φ).
//!
//! # Vision samples and wrap-around
//!
//! The block runs at the IMU rate; vision (30 Hz in the thesis) arrives less often. A
//! release with a fresh `markers` sample containing `marker_id` applies (4.6) with that Φ_k;
//! the other releases apply the gyro prediction only (λ = 1). The blend is done on the
//! circle: Φ̂ = Φ̂_pred + (1 − λ) wrap(Φ_k − Φ̂_pred), component-wise with wrap to (−π, π],
//! which equals (4.6) whenever no angle crosses ±π (θ or φ near ±π, or a heading wrap)
//! and never averages +179° and −179° into 0°. ψ is the middle angle of R_xyz: it stays in
//! [−π/2, π/2] (the decomposition is singular at ±π/2, where the marker is edge-on).
//! The first valid vision sample sets Φ̂ = Φ_k (no transient); before it Φ̂ starts at 0
//! (facing the marker) and integrates the gyro.
//!
//! # Output
//!
//! `attitude`: [`Attitude`] with q = q_ned_body, North = horizontal direction towards the
//! marker (the `frames` convention): `R_ned_body = R_ned_fixed · F · R_xyz(Φ̂) · R_cam_body`
//! with F = diag(1, −1, −1) (m′ → marker/fixed). Φ̂ = 0 gives the identity (level, facing
//! the marker). Columns `attitude.q.w|x|y|z`.
//!
//! # Ports, parameters, safe behaviour
//!
//! * in `imu`: `ImuSample` (`imu.gyro.x|y|z`, rad/s FRD; accel unused); in `markers`:
//!   `MarkerDetections` (`markers.markers.N.q_cam_marker.*`).
//! * `lambda` [0, 1], default 0.9: weight of the gyro prediction at each vision sample
//!   (time constant ≈ T_vision/(1 − λ) ≈ 0.33 s at 30 Hz); `marker_id` (default 0).
//! * T = `ctx.period_s()`.
//! * Non-finite gyro: no gyro step (Φ̂ held), counted as `bad_gyro` on the `health`
//!   output. A non-finite or non-unit vision quaternion: ignored, counted as `bad_vision`. The output is always
//!   written and always a unit quaternion.

use crate::camera_model::{
    Euler, euler_from_q_cam_marker, euler_from_r_xyz, r_mprime_marker, r_xyz,
};
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::frames::{r_cam_body, r_fixed_ned, wrap_pi};
use dart_framework::msg::{Attitude, Health, ImuSample, MarkerDetections, MarkerPose};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

const IMU: In<ImuSample> = In::new(0, "imu", "IMU sample, body FRD (gyro used)").required();
const MARKERS: In<MarkerDetections> =
    In::new(1, "markers", "vision detections, camera frame").required();
const ATTITUDE: Out<Attitude> = Out::new(0, "attitude", "q_ned_body, North towards the marker");
const BAD_GYRO: Counter = Counter::new(0, "bad_gyro", "non-finite gyro readings (Φ̂ held)");
const BAD_VISION: Counter = Counter::new(
    1,
    "bad_vision",
    "non-finite or non-unit vision attitudes (ignored)",
);
const HEALTH: Out<Health> = Out::health(1, &[BAD_GYRO.spec(), BAD_VISION.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "complementary_attitude",
    doc: "Complementary filter of FCF-CF (4.6-4.7): gyro-propagated marker attitude \
          Φ = [φ, θ, ψ] blended with the vision attitude of marker `marker_id` with weight λ; \
          gyro only between vision samples. Attitude q_ned_body out (North = towards the marker).",
    inputs: &[IMU.spec(), MARKERS.spec()],
    outputs: &[ATTITUDE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("lambda", ParamKind::Float { min: 0.0, max: 1.0 }, "1")
            .default("0.9")
            .doc("λ of (4.6): weight of the gyro prediction at a vision sample"),
        ParamSpec::new(
            "marker_id",
            ParamKind::Int {
                min: 0,
                max: u32::MAX as i64,
            },
            "1",
        )
        .default("0")
        .doc("id of the reference marker"),
    ],
    rates: RateSpec::Range { min: 1, max: 2000 },
    default_rate: 200,
    build,
    portable: true,
};

/// The complementary attitude filter.
#[derive(Clone, Debug)]
pub struct ComplementaryAttitude {
    lambda: f64,
    marker_id: u32,
    /// Φ̂, rad.
    phi_hat: Euler,
    vision_seen: bool,
    /// Vision samples fused.
    pub vision_updates: u64,
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(ComplementaryAttitude::new(
        p.f64("lambda")?,
        p.u32("marker_id")?,
    )))
}

/// q_ned_body of a marker attitude Φ (see the module doc).
pub fn q_ned_body_from_euler(e: &Euler) -> UnitQuaternion<f64> {
    let r_mprime_cam = Rotation3::from_matrix_unchecked(r_xyz(e));
    let r = r_fixed_ned().inverse() * r_mprime_marker() * r_mprime_cam * r_cam_body();
    UnitQuaternion::from_rotation_matrix(&r)
}

impl ComplementaryAttitude {
    pub fn new(lambda: f64, marker_id: u32) -> Self {
        Self {
            lambda,
            marker_id,
            phi_hat: Euler::default(),
            vision_seen: false,
            vision_updates: 0,
        }
    }

    /// Φ̂.
    pub fn estimate(&self) -> Euler {
        self.phi_hat
    }

    /// Gyro prediction Φ̂ + T Ω, exact (see module doc). `gyro` rad/s body FRD.
    pub fn predict(phi_hat: &Euler, gyro: &Vector3<f64>, dt: f64) -> Euler {
        let w_cam = r_cam_body() * gyro;
        let turn = Rotation3::new(w_cam * dt);
        euler_from_r_xyz(&(r_xyz(phi_hat) * turn.matrix()))
    }

    /// One release: gyro step (if `gyro` given and finite), then (4.6) with `vision`.
    /// Returns false when a non-finite gyro reading was rejected.
    pub fn update(&mut self, gyro: Option<&Vector3<f64>>, vision: Option<&Euler>, dt: f64) -> bool {
        let mut pred = self.phi_hat;
        let mut gyro_ok = true;
        if let Some(g) = gyro {
            if g.iter().all(|v| v.is_finite()) {
                pred = Self::predict(&self.phi_hat, g, dt);
            } else {
                gyro_ok = false;
            }
        }
        self.phi_hat = match vision {
            Some(phi) if !self.vision_seen => {
                self.vision_seen = true;
                self.vision_updates += 1;
                *phi
            }
            Some(phi) => {
                self.vision_updates += 1;
                let w = 1.0 - self.lambda;
                let blend = |p: f64, v: f64| wrap_pi(p + w * wrap_pi(v - p));
                Euler::new(
                    blend(pred.phi, phi.phi),
                    blend(pred.theta, phi.theta),
                    blend(pred.psi, phi.psi),
                )
            }
            None => pred,
        };
        gyro_ok
    }

    /// Φ of a detected marker: `Err` when its quaternion is non-finite or not unit,
    /// `Ok(None)` when the angles come out non-finite.
    fn vision_of(m: &MarkerPose) -> Result<Option<Euler>, ()> {
        let q = m.q_cam_marker.as_ref();
        let n = q.norm();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-6) {
            return Err(());
        }
        let e = euler_from_q_cam_marker(&UnitQuaternion::new_normalize(*q));
        Ok(e.is_finite().then_some(e))
    }
}

impl Block for ComplementaryAttitude {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let gyro = io.fresh(IMU).map(|s| s.gyro);
        let marker = io
            .fresh(MARKERS)
            .and_then(|det| det.find(self.marker_id))
            .copied();
        let vision = match marker.as_ref().map(Self::vision_of) {
            Some(Ok(e)) => e,
            Some(Err(())) => {
                io.count(BAD_VISION);
                None
            }
            None => None,
        };
        if !self.update(gyro.as_ref(), vision.as_ref(), ctx.period_s()) {
            io.count(BAD_GYRO);
        }
        io.write(
            ATTITUDE,
            Attitude {
                q: q_ned_body_from_euler(&self.phi_hat),
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera_model::q_cam_marker_from_euler;
    use dart_framework::math::gauss;
    use dart_framework::msg::{AnySlot, MarkerPose, Slot};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{PI, TAU};

    const DT: f64 = 1.0 / 200.0;

    fn close(a: &Euler, b: &Euler, tol: f64) -> bool {
        (a.to_vector() - b.to_vector()).norm() < tol
    }

    #[test]
    fn facing_the_marker_is_identity() {
        let q = q_ned_body_from_euler(&Euler::default());
        assert!(q.angle() < 1e-15);
    }

    #[test]
    fn output_mapping_of_each_angle() {
        // body yawed right by a (nose right, +z FRD): the marker appears turned left:
        // ψ = −a, and q_ned_body is a yaw of +a.
        let a = 0.3;
        let q = q_ned_body_from_euler(&Euler::new(0.0, 0.0, -a));
        assert!(q.angle_to(&UnitQuaternion::from_euler_angles(0.0, 0.0, a)) < 1e-14);
        // body rolled right: φ = −a
        let q = q_ned_body_from_euler(&Euler::new(-a, 0.0, 0.0));
        assert!(q.angle_to(&UnitQuaternion::from_euler_angles(a, 0.0, 0.0)) < 1e-14);
        // nose up: θ = −a
        let q = q_ned_body_from_euler(&Euler::new(0.0, -a, 0.0));
        assert!(q.angle_to(&UnitQuaternion::from_euler_angles(0.0, a, 0.0)) < 1e-14);
    }

    #[test]
    fn gyro_integration_is_exact_and_first_order_is_minus_rates() {
        // constant yaw rate 0.5 rad/s for 1 s: ψ = −0.5
        let mut f = ComplementaryAttitude::new(0.9, 0);
        let w = Vector3::new(0.0, 0.0, 0.5);
        for _ in 0..200 {
            f.update(Some(&w), None, DT);
        }
        assert!(
            close(&f.estimate(), &Euler::new(0.0, 0.0, -0.5), 1e-12),
            "{:?}",
            f.estimate()
        );
        // one small step: Φ̂ + T(−ω_x, −ω_y, −ω_z) to first order
        let p =
            ComplementaryAttitude::predict(&Euler::default(), &Vector3::new(0.2, -0.1, 0.3), DT);
        let lin = Euler::new(-0.2 * DT, 0.1 * DT, -0.3 * DT);
        assert!(close(&p, &lin, 1e-5), "{p:?}");
        // about a tilted attitude the rates are not simply added (the thesis's shortcut):
        // a yaw rate at θ = 0.8 changes φ and ψ, and the exact result agrees with the
        // rotation product.
        let e0 = Euler::new(0.1, 0.8, 0.2);
        let g = Vector3::new(0.0, 0.0, 1.0);
        let p = ComplementaryAttitude::predict(&e0, &g, 0.1);
        let expect = r_xyz(&e0) * Rotation3::new(r_cam_body() * g * 0.1).matrix();
        assert!((r_xyz(&p) - expect).norm() < 1e-14);
        assert!((p.phi - e0.phi).abs() > 1e-3);
    }

    #[test]
    fn blend_follows_4_6() {
        // zero gyro, λ = 0.5: first vision sample sets Φ̂ = 0, then vision ψ = 0.2:
        // Φ̂_n = 0.2 (1 − 0.5ⁿ): 0.1, 0.15, 0.175.
        let mut f = ComplementaryAttitude::new(0.5, 0);
        let z = Vector3::zeros();
        f.update(Some(&z), Some(&Euler::default()), DT);
        let v = Euler::new(0.05, -0.1, 0.2);
        for expect in [0.5, 0.75, 0.875] {
            f.update(Some(&z), Some(&v), DT);
            let e = Euler::new(v.phi * expect, v.theta * expect, v.psi * expect);
            assert!(close(&f.estimate(), &e, 1e-15), "{:?}", f.estimate());
        }
        // with a gyro rate, λ(Φ̂ + TΩ) + (1 − λ)Φ to first order
        let mut f = ComplementaryAttitude::new(0.8, 0);
        f.update(None, Some(&Euler::default()), DT);
        let w = Vector3::new(0.0, 0.0, 0.4); // ψ̇ = −0.4
        f.update(Some(&w), Some(&Euler::new(0.0, 0.0, 0.1)), DT);
        let expect = 0.8 * (-0.4 * DT) + 0.2 * 0.1;
        assert!(
            (f.estimate().psi - expect).abs() < 1e-9,
            "{:?}",
            f.estimate()
        );
        // λ = 1: vision ignored after initialisation; λ = 0: vision only
        let mut f = ComplementaryAttitude::new(1.0, 0);
        f.update(None, Some(&Euler::default()), DT);
        f.update(None, Some(&v), DT);
        assert_eq!(f.estimate(), Euler::default());
        let mut f = ComplementaryAttitude::new(0.0, 0);
        f.update(None, Some(&Euler::default()), DT);
        f.update(Some(&w), Some(&v), DT);
        assert!(close(&f.estimate(), &v, 1e-15));
    }

    #[test]
    fn blend_wraps_around() {
        let mut f = ComplementaryAttitude::new(0.5, 0);
        f.update(None, Some(&Euler::new(3.1, 0.0, 0.0)), DT);
        f.update(None, Some(&Euler::new(-3.1, 0.0, 0.0)), DT);
        // halfway between 3.1 and −3.1 across ±π is π, not 0
        assert!(
            (f.estimate().phi.abs() - PI).abs() < 1e-12,
            "{:?}",
            f.estimate()
        );
        let mut f = ComplementaryAttitude::new(0.75, 0);
        f.update(None, Some(&Euler::new(0.0, -3.0, 0.0)), DT);
        f.update(None, Some(&Euler::new(0.0, 3.0, 0.0)), DT);
        // −3 + 0.25 · wrap(6) = −3 + 0.25 (6 − 2π)
        let expect = -3.0 + 0.25 * (6.0 - TAU);
        assert!(
            (f.estimate().theta - expect).abs() < 1e-12,
            "{:?}",
            f.estimate()
        );
    }

    struct Rig {
        inputs: Vec<Box<dyn AnySlot>>,
        output: Vec<Box<dyn AnySlot>>,
        rng: ChaCha8Rng,
        stop: Option<String>,
        k: u64,
    }

    impl Rig {
        fn new() -> Self {
            Self {
                inputs: vec![
                    Slot::<ImuSample>::boxed(),
                    Slot::<MarkerDetections>::boxed(),
                ],
                output: SPEC.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                rng: ChaCha8Rng::seed_from_u64(0),
                stop: None,
                k: 0,
            }
        }
        fn step(
            &mut self,
            b: &mut dyn Block,
            imu: Option<ImuSample>,
            det: Option<MarkerDetections>,
        ) -> Attitude {
            let k = self.k;
            if let (Some(s), Some(v)) = (
                self.inputs[0]
                    .as_any_mut()
                    .downcast_mut::<Slot<ImuSample>>(),
                imu,
            ) {
                s.value = v;
                s.tick = Some(k);
            }
            if let (Some(s), Some(v)) = (
                self.inputs[1]
                    .as_any_mut()
                    .downcast_mut::<Slot<MarkerDetections>>(),
                det,
            ) {
                s.value = v;
                s.tick = Some(k);
            }
            let inputs: Vec<Option<&dyn AnySlot>> =
                self.inputs.iter().map(|s| Some(s.as_ref())).collect();
            let mut io = Io::new(&SPEC, &inputs, &mut self.output, k.checked_sub(1));
            let mut ctx = Context::new(k, k, 200, 200, &mut self.rng, &mut self.stop);
            b.step(&mut io, &mut ctx);
            assert_eq!(io.fault(), None);
            self.k += 1;
            self.output[0]
                .as_any()
                .downcast_ref::<Slot<Attitude>>()
                .map(|s| s.value)
                .unwrap_or_default()
        }
    }

    fn detections(id: u32, e: &Euler) -> MarkerDetections {
        let mut d = MarkerDetections::default();
        d.push(MarkerPose {
            id: 7,
            p_marker_cam: Vector3::new(0.0, 0.0, 4.0),
            q_cam_marker: q_cam_marker_from_euler(&Euler::new(1.0, 1.0, 1.0)),
        });
        d.push(MarkerPose {
            id,
            p_marker_cam: Vector3::new(0.0, 0.0, 4.0),
            q_cam_marker: q_cam_marker_from_euler(e),
        });
        d
    }

    #[test]
    fn block_uses_its_marker_and_fresh_vision_only() {
        let p = Params::resolve(SPEC.params, &[("lambda", "0.5"), ("marker_id", "3")]).unwrap();
        let bc = BuildContext {
            name: "c".into(),
            rate_hz: 200,
            base_hz: 200,
        };
        let mut b = (SPEC.build)(&p, &bc).unwrap();
        let mut rig = Rig::new();
        let still = ImuSample {
            gyro: Vector3::zeros(),
            accel: Vector3::new(0.0, 0.0, -9.81),
        };
        let e0 = Euler::default();
        let a = rig.step(b.as_mut(), Some(still), Some(detections(3, &e0)));
        assert!(a.q.angle() < 1e-14);
        let v = Euler::new(0.0, 0.0, 0.2);
        let a1 = rig.step(b.as_mut(), Some(still), Some(detections(3, &v)));
        let expect = q_ned_body_from_euler(&Euler::new(0.0, 0.0, 0.1));
        assert!(a1.q.angle_to(&expect) < 1e-12);
        // the detections are now stale: no further blending
        let a2 = rig.step(b.as_mut(), Some(still), None);
        assert!(a2.q.angle_to(&expect) < 1e-12);
        // a frame without marker 3 changes nothing
        let a3 = rig.step(b.as_mut(), Some(still), Some(detections(4, &v)));
        assert!(a3.q.angle_to(&expect) < 1e-12);
        // garbage gyro is held, garbage vision rejected
        let nan = ImuSample {
            gyro: Vector3::new(f64::NAN, 0.0, 0.0),
            ..still
        };
        let mut bad = detections(3, &v);
        bad.markers[1].q_cam_marker =
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
        let a4 = rig.step(b.as_mut(), Some(nan), Some(bad));
        assert!(a4.q.angle_to(&expect) < 1e-12);
        assert!((a4.q.norm() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn fuses_noisy_vision_and_biased_gyro() {
        // yaw oscillation in front of the marker: vision at 200/7 ≈ 28.6 Hz with 2°
        // noise, gyro with a 0.01 rad/s bias. The fused error is below both the vision
        // noise and the gyro-only drift.
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let noise = 2f64.to_radians();
        let truth = |t: f64| {
            Euler::new(
                0.1 * libm::sin(TAU * 0.3 * t),
                0.05,
                0.4 * libm::sin(TAU * 0.2 * t),
            )
        };
        let mut fused = ComplementaryAttitude::new(0.9, 0);
        let mut gyro_only = ComplementaryAttitude::new(1.0, 0);
        let bias = Vector3::new(0.01, 0.01, -0.01);
        let (mut e_f, mut e_g, mut e_v, mut n) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..(60 * 200) {
            let t = k as f64 * DT;
            let r_prev = Rotation3::from_matrix_unchecked(r_xyz(&truth(t - DT)));
            let r_now = Rotation3::from_matrix_unchecked(r_xyz(&truth(t)));
            // R_m'_cam(k) = R_m'_cam(k−1) exp([ω_cam]× T): ω_cam from the relative turn
            let w_cam = (r_prev.inverse() * r_now).scaled_axis() / DT;
            let gyro = r_cam_body().inverse() * w_cam + bias;
            let vision = (k % 7 == 0).then(|| {
                let e = truth(t);
                Euler::new(
                    e.phi + noise * gauss(&mut rng),
                    e.theta + noise * gauss(&mut rng),
                    e.psi + noise * gauss(&mut rng),
                )
            });
            fused.update(Some(&gyro), vision.as_ref(), DT);
            gyro_only.update(Some(&gyro), vision.as_ref(), DT);
            if k > 200 {
                let tr = truth(t).to_vector();
                e_f += (fused.estimate().to_vector() - tr).norm_squared();
                e_g += (gyro_only.estimate().to_vector() - tr).norm_squared();
                if let Some(v) = vision {
                    e_v += (v.to_vector() - tr).norm_squared() * 7.0;
                }
                n += 1.0;
            }
        }
        let (rf, rg, rv) = ((e_f / n).sqrt(), (e_g / n).sqrt(), (e_v / n).sqrt());
        eprintln!(
            "complementary: fused {:.3} deg, gyro only {:.3} deg, vision {:.3} deg RMS",
            rf.to_degrees(),
            rg.to_degrees(),
            rv.to_degrees()
        );
        assert!(rf < 0.5 * rv && rf < 0.2 * rg, "{rf} {rg} {rv}");
        assert!(rf.to_degrees() < 1.5, "{rf}");
    }
}
