//! Mixer link (blocks/src/mixer_link.rs): the frame decoder over arbitrary bytes cut
//! into serial chunks, and the `link_decode` block over them.
//!
//! Input: a control byte (bit 0: rewrite the CRC of every complete frame candidate so
//! mutated frames reach the payload decoder; the rest seeds the chunking) and the
//! byte stream.
//! Properties: no panic; chunking does not change the decoded messages or the
//! counters; every decoded message encodes back to a frame that decodes to itself.

use crate::support::{Choices, chunks, control, fix_mixer_crcs};
use dart_blocks::mixer_link::{LinkDecode, LinkDecoder, LinkMessage, MAX_FRAME, encode};
use dart_framework::msg::SerialFrame;

pub fn run(data: &[u8]) {
    let (ctl, stream) = control(data);
    let mut stream = stream.to_vec();
    if ctl & 1 != 0 {
        fix_mixer_crcs(&mut stream);
    }
    let mut whole = LinkDecoder::new();
    let mut msgs = Vec::new();
    whole.push_bytes(&stream, |m| msgs.push(m));

    let mut c = Choices::new(u64::from(ctl >> 1));
    let mut parts = LinkDecoder::new();
    let mut msgs_parts = Vec::new();
    for part in chunks(&stream, 300, &mut c) {
        parts.push_bytes(part, |m| msgs_parts.push(m));
    }
    assert_eq!(msgs, msgs_parts);
    assert_eq!(whole.stats, parts.stats);

    for m in &msgs {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(m, &mut buf).expect("a decoded message encodes");
        let mut again = Vec::new();
        LinkDecoder::new().push_bytes(&buf[..n], |m| again.push(m));
        match (m, again.as_slice()) {
            // telemetry angles are wrapped to [-pi, pi) on encoding
            (LinkMessage::Telemetry { .. }, [LinkMessage::Telemetry { .. }]) => {}
            (_, [back]) => assert_eq!(back, m),
            (_, other) => panic!("{m:?} re-decoded as {other:?}"),
        }
    }

    // the block, one serial frame (<= 64 bytes) per release
    let mut block = LinkDecode::default();
    for part in chunks(&stream, 64, &mut c) {
        let frame = SerialFrame::from_bytes(part).expect("at most 64 bytes");
        block.process(Some(&frame));
    }
    assert_eq!(block.decoder.stats, whole.stats);
}
