//! Step time of the control and trajectory blocks (`control_routine`,
//! `line_trajectory`) and of the library pieces they use (`Pid`, `GoToPoint`).

use criterion::{Criterion, criterion_group, criterion_main};
use dart_blocks::go_to_point::GoToPoint;
use dart_blocks::pid::{Pid, PidGains};
use dart_blocks::{control_routine, line_trajectory};
use dart_framework::block::BuildContext;
use dart_framework::msg::{AnySlot, FlightMode, Pose, Setpoint, Slot};
use dart_framework::{BlockSpec, Context, Io, Message, Params};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use std::hint::black_box;

const BASE_HZ: u64 = 6600;

fn published<T: Message>(v: T) -> Box<dyn AnySlot> {
    Box::new(Slot {
        value: v,
        tick: Some(0),
    })
}

/// Steps `spec`'s block built with defaults, inputs `inputs`, at 22 Hz.
fn bench_block(c: &mut Criterion, name: &str, spec: &BlockSpec, inputs: Vec<Box<dyn AnySlot>>) {
    let params = Params::resolve(spec.params, &[]).unwrap();
    let bctx = BuildContext {
        name: name.into(),
        rate_hz: 22,
        base_hz: BASE_HZ,
    };
    let mut block = (spec.build)(&params, &bctx).unwrap();
    let ins: Vec<Option<&dyn AnySlot>> = inputs.iter().map(|s| Some(&**s)).collect();
    let mut outputs: Vec<Box<dyn AnySlot>> =
        spec.outputs.iter().map(|p| p.msg.new_slot()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut stop = None;
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            let mut ctx = Context::new(k * 300, k, BASE_HZ, 22, &mut rng, &mut stop);
            let mut io = Io::new(spec, &ins, &mut outputs, None);
            block.step(&mut io, &mut ctx);
            k = (k + 1) % 1_000_000;
        })
    });
}

fn benches(c: &mut Criterion) {
    let pose = Pose {
        p_fixed: Vector3::new(0.3, -0.1, 4.2),
        psi: 0.2,
        valid: true,
        ..Pose::default()
    };
    let sp = Setpoint {
        p_fixed: Vector3::new(0.0, 0.0, 4.0),
        v_fixed: Vector3::zeros(),
        psi: 0.0,
    };
    let mode = FlightMode {
        autonomous: true,
        mission: true,
    };
    bench_block(
        c,
        "control_routine_step",
        &control_routine::SPEC,
        vec![published(pose), published(sp), published(mode)],
    );
    bench_block(
        c,
        "line_trajectory_step",
        &line_trajectory::SPEC,
        vec![published(mode)],
    );
    let mut pid = Pid::new(PidGains::new(0.3, 0.05, 0.25), 0.05, -0.5, 0.5).unwrap();
    let mut e = 0.0f64;
    c.bench_function("pid_step", |b| {
        b.iter(|| {
            e = (e + 0.01) % 1.0;
            black_box(pid.step(black_box(e), 1.0 / 22.0))
        })
    });
    let g = GoToPoint::new(
        Vector3::new(0.0, 0.0, 4.0),
        0.0,
        Vector3::new(1.0, 0.5, 2.0),
        0.5,
        0.8,
        0.5,
    )
    .unwrap();
    let mut t = 0.0f64;
    c.bench_function("go_to_point_at", |b| {
        b.iter(|| {
            t = (t + 0.01) % 6.0;
            black_box(g.at(black_box(t)))
        })
    });
}

criterion_group!(control, benches);
criterion_main!(control);
