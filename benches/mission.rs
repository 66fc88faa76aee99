//! Step time of the gate-mission pieces (docs/mission.md): the crossing-gate method
//! (5.4-5.14), one updateMap (5.15) on a full map, and a `planner_core` release with
//! and without a fresh detection of three gates.

use criterion::{Criterion, criterion_group, criterion_main};
use dart_blocks::gate_endpoints::{BodyPose, CameraMount, GateEndpoints, gate_endpoints};
use dart_blocks::planner_core;
use dart_blocks::update_map::{MAP_CAPACITY, MissionMap, Norm};
use dart_framework::block::BuildContext;
use dart_framework::msg::frames::{q_fixed_body_level, rot_heading};
use dart_framework::msg::{AnySlot, FlightMode, MarkerDetections, MarkerPose, Pose, Slot};
use dart_framework::{Context, Io, Params};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn body() -> BodyPose {
    BodyPose {
        p_fixed: Vector3::new(0.2, 1.1, 3.0),
        q_fixed_body: q_fixed_body_level(0.1) * UnitQuaternion::from_euler_angles(0.05, -0.03, 0.0),
    }
}

/// A gate seen by the forward camera of `body()`.
fn seen(id: u32, p: Vector3<f64>, yaw: f64) -> MarkerPose {
    let b = body();
    let m = CameraMount::forward(Vector3::zeros());
    let q_fixed_cam = b.q_fixed_body * m.q_cam_body.inverse();
    MarkerPose {
        id,
        p_marker_cam: q_fixed_cam.inverse() * (p - b.p_fixed),
        q_cam_marker: q_fixed_cam.inverse() * rot_heading(yaw),
    }
}

fn bench(c: &mut Criterion) {
    let m = seen(0, Vector3::new(0.0, 1.0, 0.0), 0.3);
    let mount = CameraMount::forward(Vector3::new(0.1, 0.0, 0.0));
    let (o1, o2) = (Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.0));
    let b = body();
    c.bench_function("mission/gate_endpoints", |bn| {
        bn.iter(|| {
            gate_endpoints(
                black_box(&m.p_marker_cam),
                black_box(&m.q_cam_marker),
                black_box(&b),
                &mount,
                &o1,
                &o2,
            )
        })
    });

    let mut map = MissionMap::new(0.1, Norm::Euclidean);
    let g = GateEndpoints::default();
    for id in 0..MAP_CAPACITY as u32 {
        map.update(id * 3, &g);
    }
    c.bench_function("mission/update_map_keep_full16", |bn| {
        bn.iter(|| map.update(black_box(27), black_box(&g)))
    });

    let params = Params::resolve(
        planner_core::SPEC.params,
        &[("sequence", "[0, 1, 2]"), ("speed", "0.8")],
    )
    .unwrap();
    let bctx = BuildContext {
        name: "planner".into(),
        rate_hz: 200,
        base_hz: 6600,
    };
    let mut block = (planner_core::SPEC.build)(&params, &bctx).unwrap();
    let pose = Slot::<Pose> {
        value: Pose {
            p_fixed: b.p_fixed,
            v_fixed: Vector3::zeros(),
            q_fixed_body: b.q_fixed_body,
            psi: 0.1,
            valid: true,
        },
        tick: Some(33_000),
    };
    let mut gates = Slot::<MarkerDetections>::default();
    gates.value.capture_tick = 33_000;
    gates.value.push(seen(0, Vector3::new(0.0, 1.0, 0.0), 0.3));
    gates
        .value
        .push(seen(1, Vector3::new(1.0, 1.2, -3.0), -0.2));
    gates
        .value
        .push(seen(2, Vector3::new(-1.0, 1.0, -6.0), 0.5));
    gates.tick = Some(33_000);
    let mode = Slot::<FlightMode> {
        value: FlightMode {
            autonomous: true,
            mission: true,
        },
        tick: Some(0),
    };
    let mut outputs: Vec<Box<dyn AnySlot>> = planner_core::SPEC
        .outputs
        .iter()
        .map(|o| o.msg.new_slot())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut stop = None;
    let inputs: [Option<&dyn AnySlot>; 3] = [Some(&pose), Some(&gates), Some(&mode)];
    let tick = 33_033;
    for (name, prev) in [
        ("mission/planner_core_step_3_gates", None),
        ("mission/planner_core_step_no_detection", Some(tick)),
    ] {
        c.bench_function(name, |bn| {
            bn.iter(|| {
                let mut io = Io::new(&planner_core::SPEC, &inputs, &mut outputs, prev);
                let mut ctx = Context::new(tick, 1001, 6600, 200, &mut rng, &mut stop);
                block.step(&mut io, &mut ctx);
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
