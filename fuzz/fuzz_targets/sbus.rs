//! SBUS (blocks/src/sbus.rs): the streaming decoder over arbitrary bytes cut into
//! serial chunks, and the `sbus_decode` block's release logic over them.
//!
//! Input: a control byte (chunking seed, tick steps) and the byte stream.
//! Properties: no panic; every byte is accounted for (skipped + 25 per good frame +
//! at most 24 buffered); chunking does not change what is decoded; every decoded
//! frame packs back to a frame that parses to itself; channels stay in 880..=2159 µs.
#![no_main]

use dart_blocks::sbus::{FRAME_LEN, SbusDecode, SbusDecoder, SbusFrame, US_MAX, US_MIN};
use dart_framework::msg::SerialFrame;
use dart_fuzz::{Choices, chunks, control};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (ctl, stream) = control(data);
    let mut whole = SbusDecoder::new();
    let mut frames = Vec::new();
    for &b in stream {
        if let Some(f) = whole.push(b) {
            assert_eq!(SbusFrame::parse(&f.pack()), Some(f));
            frames.push(f);
        }
    }
    let s = whole.stats;
    assert_eq!(s.frames as usize, frames.len());
    let used = s.bytes_skipped + FRAME_LEN as u64 * s.frames;
    let total = stream.len() as u64;
    assert!(
        used <= total && total - used < FRAME_LEN as u64,
        "{s:?} of {total}"
    );

    // the block, fed chunks of at most 64 bytes at irregular ticks
    let mut c = Choices::new(u64::from(ctl));
    let mut block = SbusDecode::new(c.range(0, 50) as u64);
    let mut now = 0u64;
    let mut chunked = Vec::new();
    for part in chunks(stream, 64, &mut c) {
        now += c.range(0, 20) as u64;
        let frame = SerialFrame::from_bytes(part).expect("at most 64 bytes");
        let fresh = (c.next_u64() & 7 != 0).then_some(&frame);
        if fresh.is_none() {
            // a release without input first, then the chunk
            let (out, _) = block.process(None, now);
            check(out);
            now += 1;
        }
        let (out, stats) = block.process(Some(&frame), now);
        check(out);
        chunked.push(stats.frames);
    }
    assert_eq!(block.decoder.stats.frames, s.frames);
    assert_eq!(block.decoder.stats.bytes_skipped, s.bytes_skipped);
    assert_eq!(block.decoder.stats.bad_frames, s.bad_frames);
});

fn check(out: Option<dart_framework::msg::RcChannels>) {
    if let Some(rc) = out {
        assert_eq!(rc.count, 16);
        assert!(
            rc.us.iter().all(|u| (US_MIN..=US_MAX).contains(u)),
            "{rc:?}"
        );
    }
}
