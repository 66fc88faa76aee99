//! Step time of the simulator blocks (`docs/simulator.md`).

use criterion::{Criterion, criterion_group, criterion_main};
use dart_framework::block::BuildContext;
use dart_framework::msg::{BodyState, MotorCommands, MsgType, RcChannels, Slot};
use dart_framework::{BlockSpec, Context, Io, Params};
use dart_sim as sim;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Builds `spec` with default parameters (plus `given`) at `rate` and benches its
/// `step` with fixed inputs.
fn bench_block(
    c: &mut Criterion,
    name: &str,
    spec: &BlockSpec,
    rate: u32,
    given: &[(&str, &str)],
    inputs: Vec<Box<dyn dart_framework::msg::AnySlot>>,
) {
    let params = Params::resolve(spec.params, given).unwrap();
    let ctx = BuildContext {
        name: name.into(),
        rate_hz: rate,
        base_hz: u64::from(rate),
    };
    let mut block = (spec.build)(&params, &ctx).unwrap();
    let mut outputs: Vec<_> = spec.outputs.iter().map(|p| p.msg.new_slot()).collect();
    let refs: Vec<Option<&dyn dart_framework::msg::AnySlot>> =
        inputs.iter().map(|s| Some(&**s)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut stop = None;
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            let mut io = Io::new(spec, &refs, &mut outputs, None);
            let mut cx = Context::for_tool(k, k, rate, &mut rng, &mut stop);
            block.step(&mut io, &mut cx);
            k += 1;
            black_box(&outputs);
        })
    });
}

fn slot<T: dart_framework::Message>(v: T) -> Box<dyn dart_framework::msg::AnySlot> {
    let mut s = MsgType::of::<T>().new_slot();
    if let Some(s) = s.as_any_mut().downcast_mut::<Slot<T>>() {
        s.value = v;
        s.tick = Some(0);
    }
    s
}

fn hover_state() -> BodyState {
    let mut q = sim::quadrotor::Quadrotor::new(sim::airframe::DART2, 0.001, 1, false, -10.0);
    q.x.p = nalgebra::Vector3::new(0.0, 0.0, 4.0);
    q.body_state()
}

fn benches(c: &mut Criterion) {
    let hover = sim::airframe::DART2.hover_throttle();
    bench_block(
        c,
        "quadrotor step (1 kHz, 1 RK4 substep)",
        &sim::quadrotor::SPEC,
        1000,
        &[],
        vec![slot(MotorCommands {
            throttle: [hover; 4],
        })],
    );
    bench_block(
        c,
        "quadrotor step (200 Hz, 5 RK4 substeps)",
        &sim::quadrotor::SPEC,
        200,
        &[],
        vec![slot(MotorCommands {
            throttle: [hover; 4],
        })],
    );
    let mut rc = RcChannels::default();
    rc.us[2] = 1290;
    bench_block(
        c,
        "flight_controller step (500 Hz)",
        &sim::flight_controller::SPEC,
        500,
        &[],
        vec![slot(rc), slot(hover_state())],
    );
    bench_block(
        c,
        "imu_sensor step (200 Hz)",
        &sim::imu_sensor::SPEC,
        200,
        &[],
        vec![slot(hover_state())],
    );
    bench_block(
        c,
        "marker_camera step (60 Hz, 1 marker)",
        &sim::marker_camera::SPEC,
        60,
        &[],
        vec![slot(hover_state())],
    );
    bench_block(
        c,
        "t265 step (200 Hz)",
        &sim::t265::SPEC,
        200,
        &[],
        vec![slot(hover_state())],
    );
    bench_block(c, "pilot step", &sim::pilot::SPEC, 44, &[], vec![]);
}

criterion_group!(sim_benches, benches);
criterion_main!(sim_benches);
