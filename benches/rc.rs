//! Step cost of the RC-path blocks (docs/rc.md). `Context` has no public constructor
//! outside the framework, so each bench calls the pure function the block's `step`
//! wraps (the step adds one input read and one output write).

use criterion::{Criterion, criterion_group, criterion_main};
use dart_blocks::hybrid_mixer::{HybridMixer, MixerConfig, ThrottleMix};
use dart_blocks::mixer_link::{LinkDecode, LinkEncode};
use dart_blocks::ppm::{PpmDecode, encode_frame};
use dart_blocks::rc_encoding::RcEncoding;
use dart_blocks::sbus::{SbusDecode, SbusEncode};
use dart_framework::msg::{AttitudeCommand, MixerTelemetry, RcChannels};
use std::hint::black_box;

fn pilot() -> RcChannels {
    let mut r = RcChannels::default();
    r.us[..6].copy_from_slice(&[1450, 1520, 1400, 1500, 2000, 1000]);
    r
}

fn bench(c: &mut Criterion) {
    let cmd = AttitudeCommand {
        roll: 0.1,
        pitch: -0.05,
        yaw_rate: 0.3,
        thrust: 0.47,
    };
    let mut enc = RcEncoding::new(30.0, 200.0, 1000, 2000, 1500);
    c.bench_function("rc_encoding", |b| {
        b.iter(|| black_box(enc.encode(black_box(&cmd), None)))
    });

    let mut mixer = HybridMixer::new(MixerConfig {
        timeout_ticks: 1320,
        pilot_timeout_ticks: 3300,
        recover_frames: 3,
        latch: false,
        throttle_mix: ThrottleMix::Offset,
        min_us: 1000,
        max_us: 2000,
    });
    let (p, a) = (pilot(), enc.encode(&cmd, None));
    let mut t = 0u64;
    c.bench_function("hybrid_mixer", |b| {
        b.iter(|| {
            t += 150;
            black_box(mixer.mix(Some((&p, t)), Some((&a, t)), t))
        })
    });

    let mut clamped = 0;
    c.bench_function("ppm_encode", |b| {
        b.iter(|| black_box(encode_frame(black_box(&p), 8, 22_500, &mut clamped)))
    });
    let ppm = encode_frame(&p, 8, 22_500, &mut clamped);
    let mut pd = PpmDecode::new(8, 1980);
    c.bench_function("ppm_decode", |b| {
        b.iter(|| {
            t += 150;
            black_box(pd.process(Some(black_box(&ppm)), t))
        })
    });

    let mut se = SbusEncode::default();
    c.bench_function("sbus_encode", |b| {
        b.iter(|| black_box(se.encode(black_box(&p))))
    });
    let sbus = se.encode(&p);
    let mut sd = SbusDecode::new(1980);
    c.bench_function("sbus_decode", |b| {
        b.iter(|| {
            t += 66;
            black_box(sd.process(Some(black_box(&sbus)), t))
        })
    });

    let tele = MixerTelemetry {
        battery_v: 15.1,
        roll: 0.01,
        pitch: -0.02,
        yaw: 1.0,
        ..MixerTelemetry::default()
    };
    let mut le = LinkEncode::default();
    c.bench_function("link_encode_setpoints", |b| {
        b.iter(|| black_box(le.encode(Some(black_box(&a)), None, None)))
    });
    c.bench_function("link_encode_rc_input_telemetry", |b| {
        b.iter(|| black_box(le.encode(None, Some(black_box(&p)), Some(&tele))))
    });
    let down = le.encode(Some(&a), None, None);
    let up = le.encode(None, Some(&p), Some(&tele));
    let mut ld = LinkDecode::default();
    c.bench_function("link_decode_setpoints", |b| {
        b.iter(|| black_box(ld.process(Some(black_box(&down)))))
    });
    c.bench_function("link_decode_rc_input_telemetry", |b| {
        b.iter(|| black_box(ld.process(Some(black_box(&up)))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
