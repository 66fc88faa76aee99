//! Step time of the vision blocks on a 660x660 frame: `marker_detector` (detection +
//! IPPE pose of one 0.16 m tag at 1.5 m, both backends) and `camera_render` (one tag,
//! barrel distortion, blur, noise).

use criterion::{Criterion, criterion_group, criterion_main};
use dart_blocks::camera_model::CameraModel;
use dart_framework::block::BuildContext;
use dart_framework::msg::{AnySlot, CameraPose, GrayFrame, Slot};
use dart_framework::{Block, BlockSpec, Context, Io, MsgType, Params};
use dart_sim::camera_render as render;
use dart_sim::camera_render::WorldTag;
use dart_sim::scene::{look_at, render_tag};
use dart_vision::detector;
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use std::hint::black_box;

fn build(spec: &BlockSpec, params: &[(&str, &str)]) -> Box<dyn Block> {
    let p = Params::resolve(spec.params, params).expect("params");
    let bc = BuildContext {
        name: spec.kind.into(),
        rate_hz: 30,
        base_hz: 30,
    };
    (spec.build)(&p, &bc).expect("build")
}

fn pose() -> CameraPose {
    look_at(Vector3::new(0.3, 0.2, 1.5), Vector3::zeros(), 0.2)
}

fn frame_slot() -> Box<dyn AnySlot> {
    let camera = CameraModel {
        k_ud: 0.1,
        ..CameraModel::default()
    };
    let tag = WorldTag {
        id: 3,
        size: 0.16,
        p_fixed: (0.0, 0.0, 0.0),
        psi: 0.3,
    };
    let (frame, ..) = render_tag(camera, tag, &pose(), 2.0, 1);
    let mut s = MsgType::of::<GrayFrame>().new_slot();
    if let Some(s) = s.as_any_mut().downcast_mut::<Slot<GrayFrame>>() {
        s.value = *frame;
        s.tick = Some(0);
    }
    s
}

fn step(
    c: &mut Criterion,
    name: &str,
    spec: &BlockSpec,
    params: &[(&str, &str)],
    input: &dyn AnySlot,
) {
    let mut b = build(spec, params);
    let mut outputs: Vec<Box<dyn AnySlot>> =
        spec.outputs.iter().map(|o| o.msg.new_slot()).collect();
    let inputs = [Some(input)];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut stop = None;
    c.bench_function(name, |bench| {
        bench.iter(|| {
            let mut io = Io::new(spec, &inputs, &mut outputs, None);
            let mut ctx = Context::new(0, 0, 30, 30, &mut rng, &mut stop);
            b.step(&mut io, &mut ctx);
            black_box(io.written_mask())
        })
    });
}

fn benches(c: &mut Criterion) {
    let cam =
        "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.1, width: 660, height: 660)";
    let frame = frame_slot();
    step(
        c,
        "marker_detector apriltag 660x660",
        &detector::SPEC,
        &[("camera", cam)],
        &*frame,
    );
    step(
        c,
        "marker_detector opencv 660x660",
        &detector::SPEC,
        &[("camera", cam), ("backend", "\"opencv\"")],
        &*frame,
    );
    let mut p = MsgType::of::<CameraPose>().new_slot();
    if let Some(s) = p.as_any_mut().downcast_mut::<Slot<CameraPose>>() {
        s.value = pose();
        s.tick = Some(0);
    }
    step(
        c,
        "camera_render one tag 660x660",
        &render::SPEC,
        &[
            ("camera", cam),
            (
                "tags",
                "[(id: 3, size: 0.16, p_fixed: (0.0, 0.0, 0.0), psi: 0.3)]",
            ),
        ],
        &*p,
    );
    step(
        c,
        "camera_render three tags at 0.6 m 660x660",
        &render::SPEC,
        &[
            ("camera", cam),
            (
                "tags",
                "[(id: 3, size: 0.16, p_fixed: (0.0, 0.0, 0.0)), (id: 4, size: 0.16, p_fixed: (-0.3, 0.0, 0.1)), (id: 5, size: 0.16, p_fixed: (0.3, 0.1, -0.1), psi: 0.5)]",
            ),
        ],
        &*p,
    );
}

criterion_group!(vision, benches);
criterion_main!(vision);
