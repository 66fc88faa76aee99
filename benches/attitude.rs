//! Step time of the attitude blocks: `madgwick` (both forms) and `complementary_attitude`
//! (gyro-only release and release with a fresh vision sample).

use criterion::{Criterion, criterion_group, criterion_main};
use dart_blocks::{complementary_attitude, madgwick};
use dart_framework::block::BuildContext;
use dart_framework::msg::{AnySlot, ImuSample, MarkerDetections, MarkerPose, Slot};
use dart_framework::{Block, BlockSpec, Context, Io, MsgType, Params};
use nalgebra::{UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use std::hint::black_box;

fn build(spec: &BlockSpec, params: &[(&str, &str)]) -> Box<dyn Block> {
    let p = Params::resolve(spec.params, params).expect("params");
    let bc = BuildContext {
        name: spec.kind.into(),
        rate_hz: 200,
        base_hz: 200,
    };
    (spec.build)(&p, &bc).expect("build")
}

fn imu_slot() -> Box<dyn AnySlot> {
    let mut s = MsgType::of::<ImuSample>().new_slot();
    if let Some(s) = s.as_any_mut().downcast_mut::<Slot<ImuSample>>() {
        s.value = ImuSample {
            gyro: Vector3::new(0.01, -0.02, 0.3),
            accel: Vector3::new(0.3, -0.2, -9.8),
        };
        s.tick = Some(0);
    }
    s
}

fn markers_slot(fresh: bool) -> Box<dyn AnySlot> {
    let mut s = MsgType::of::<MarkerDetections>().new_slot();
    if let Some(s) = s.as_any_mut().downcast_mut::<Slot<MarkerDetections>>() {
        s.value.push(MarkerPose {
            id: 0,
            p_marker_cam: Vector3::new(0.1, 0.2, 4.0),
            q_cam_marker: UnitQuaternion::from_euler_angles(3.1, 0.05, -0.1),
        });
        s.tick = fresh.then_some(0);
    }
    s
}

fn run(
    c: &mut Criterion,
    name: &str,
    spec: &BlockSpec,
    params: &[(&str, &str)],
    inputs: Vec<Box<dyn AnySlot>>,
) {
    let mut block = build(spec, params);
    let refs: Vec<Option<&dyn AnySlot>> = inputs.iter().map(|s| Some(s.as_ref())).collect();
    let mut outputs: Vec<_> = spec.outputs.iter().map(|p| p.msg.new_slot()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut stop = None;
    c.bench_function(name, |b| {
        b.iter(|| {
            let mut io = Io::new(spec, &refs, &mut outputs, None);
            let mut ctx = Context::new(0, 0, 200, 200, &mut rng, &mut stop);
            block.step(black_box(&mut io), &mut ctx);
        })
    });
}

fn attitude(c: &mut Criterion) {
    run(
        c,
        "madgwick_beta_step",
        &madgwick::SPEC,
        &[],
        vec![imu_slot()],
    );
    run(
        c,
        "madgwick_fused_step",
        &madgwick::SPEC,
        &[("form", "\"fused\"")],
        vec![imu_slot()],
    );
    run(
        c,
        "complementary_attitude_gyro_step",
        &complementary_attitude::SPEC,
        &[],
        vec![imu_slot(), markers_slot(false)],
    );
    run(
        c,
        "complementary_attitude_vision_step",
        &complementary_attitude::SPEC,
        &[],
        vec![imu_slot(), markers_slot(true)],
    );
}

criterion_group!(benches, attitude);
criterion_main!(benches);
