//! Step time of the position estimators (4.5) and the latency filter (4.23-4.30).
//! Run: `cargo bench --bench estimators -- --quick`.

use criterion::{Criterion, criterion_group, criterion_main};
use dart_framework::block::BuildContext;
use dart_framework::msg::{
    AnySlot, Attitude, ImuSample, MarkerDetections, MarkerPose, Message, MsgType, Pose, Slot,
};
use dart_framework::{BlockSpec, Context, Io, Params};
use nalgebra::{UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use std::hint::black_box;

fn slot<T: Message>(v: T) -> Box<dyn AnySlot> {
    let mut s = MsgType::of::<T>().new_slot();
    if let Some(s) = s.as_any_mut().downcast_mut::<Slot<T>>() {
        s.value = v;
        s.tick = Some(0);
    }
    s
}

fn bench_block(c: &mut Criterion, spec: &BlockSpec, inputs: Vec<Box<dyn AnySlot>>) {
    let p = Params::resolve(spec.params, &[]).unwrap();
    let bc = BuildContext {
        name: spec.kind.into(),
        rate_hz: 200,
        base_hz: 6600,
    };
    let mut block = (spec.build)(&p, &bc).unwrap();
    let mut outputs: Vec<Box<dyn AnySlot>> =
        spec.outputs.iter().map(|o| o.msg.new_slot()).collect();
    let ins: Vec<Option<&dyn AnySlot>> = inputs.iter().map(|s| Some(&**s)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut stop = None;
    // past the latency filter's 1400-sample calibration
    for k in 0..1500 {
        let mut io = Io::new(spec, &ins, &mut outputs, None);
        let mut ctx = Context::new(0, k, 6600, 200, &mut rng, &mut stop);
        block.step(&mut io, &mut ctx);
    }
    c.bench_function(&format!("{}/step", spec.kind), |b| {
        b.iter(|| {
            // prev_release None: every input is fresh, so each step does the full update
            let mut io = Io::new(spec, black_box(&ins), &mut outputs, None);
            let mut ctx = Context::new(0, 0, 6600, 200, &mut rng, &mut stop);
            block.step(&mut io, &mut ctx);
        })
    });
}

fn estimators(c: &mut Criterion) {
    let q = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.2);
    let imu = ImuSample {
        gyro: Vector3::new(0.01, -0.02, 0.03),
        accel: Vector3::new(0.1, 0.2, -9.8),
    };
    let mut det = MarkerDetections::default();
    for id in 0..4 {
        det.push(MarkerPose {
            id: 3 - id,
            p_marker_cam: Vector3::new(0.1, -0.2, 4.0),
            q_cam_marker: UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.05, 0.1),
        });
    }
    for spec in [
        dart_blocks::fcf_cf::SPEC,
        dart_blocks::fcf_mf::SPEC,
        dart_blocks::scf_mf_2dof::SPEC,
        dart_blocks::scf_mf_3dof::SPEC,
    ] {
        bench_block(c, &spec, vec![slot(imu), slot(Attitude { q }), slot(det)]);
    }
    let vision = Pose {
        p_fixed: Vector3::new(0.1, 1.0, 4.0),
        valid: true,
        ..Default::default()
    };
    bench_block(
        c,
        &dart_blocks::latency_filter::SPEC,
        vec![slot(imu), slot(Attitude { q }), slot(vision)],
    );
}

criterion_group!(benches, estimators);
criterion_main!(benches);
