//! MAVLink (drivers/src/mav_link.rs, pose_input.rs, autopilot.rs): the counting frame
//! scanner over a serial stream or UDP datagrams, then every accepted frame through
//! the pose conversion and the autopilot state machine, as the drivers do.
//!
//! Input: two control bytes (bit 0: rewrite the CRC of every complete frame
//! candidate, so mutated frames reach the payload parser; bit 1: datagrams instead of
//! a stream; the rest: chunking seed and pose-input settings) and the bytes.
//! Properties: no panic; the stream decodes the same whole or chunked; a pose marked
//! valid is finite with a unit quaternion.

use crate::support::{Choices, chunks, control, fix_mavlink_crcs};
use dart_drivers::autopilot::AutopilotState;
use dart_drivers::mav_link::{MavDecoder, MavIn};
use dart_drivers::pose_input::{FrameAlignment, PoseConfig, PoseTracker};
use nalgebra::Vector3;
use std::time::Duration;

pub fn run(data: &[u8]) {
    let (ctl, rest) = control(data);
    let (knobs, stream) = control(rest);
    let mut stream = stream.to_vec();
    if ctl & 1 != 0 {
        fix_mavlink_crcs(&mut stream);
    }
    let mut c = Choices::new(u64::from(ctl >> 2));
    let mut got: Vec<MavIn> = Vec::new();
    let mut clock = 0u64;
    let mut dec = MavDecoder::new();
    if ctl & 2 != 0 {
        for dgram in chunks(&stream, 600, &mut c) {
            clock += c.range(0, 30_000_000) as u64;
            dec.push_datagram(dgram, clock, |m| got.push(m));
        }
    } else {
        let mut whole = MavDecoder::new();
        let mut all = Vec::new();
        whole.push(&stream, 0, |m| all.push(m));
        for part in chunks(&stream, 64, &mut c) {
            dec.push(part, 0, |m| got.push(m));
        }
        // (compared as text: NaN fields are equal there)
        assert_eq!(format!("{all:?}"), format!("{got:?}"));
        assert_eq!(whole.stats, dec.stats);
        // arrival stamps for the trackers below
        for m in &mut got {
            clock += c.range(0, 30_000_000) as u64;
            m.arrival_ns = clock;
        }
    }

    let mut cfg = PoseConfig::new("udpin:127.0.0.1:0");
    cfg.min_quality = (knobs & 0x0F) as i8 * 8 - 8;
    cfg.reset_hold_samples = u32::from(knobs >> 4 & 3);
    cfg.source_system = (knobs & 0x40 != 0).then_some(1);
    cfg.alignment = FrameAlignment {
        origin_fixed: Vector3::new(0.5, 0.0, 2.0),
        yaw0: if knobs & 0x80 != 0 { 0.3 } else { 0.0 },
    };
    let mut poses = PoseTracker::new(&cfg);
    let mut ap = AutopilotState::new(None, Duration::from_millis(1500));
    for m in &got {
        if let Some(s) = poses.handle(m) {
            let p = &s.pose;
            assert_eq!(p.valid, s.invalid.is_none());
            if p.valid {
                let finite = p
                    .p_fixed
                    .iter()
                    .chain(p.v_fixed.iter())
                    .all(|v| v.is_finite())
                    && p.psi.is_finite()
                    && p.q_fixed_body.coords.iter().all(|v| v.is_finite());
                assert!(finite, "valid pose with non-finite values: {s:?}");
                assert!((p.q_fixed_body.norm() - 1.0).abs() < 1e-9, "{s:?}");
            }
        }
        ap.handle(m);
        ap.tick(m.arrival_ns);
        let st = &ap.status;
        assert!(!st.attitude_valid || [st.roll, st.pitch, st.yaw].iter().all(|v| v.is_finite()));
    }
}
