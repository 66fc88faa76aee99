//! PPM (blocks/src/ppm.rs): the interval decoder over arbitrary little-endian u16
//! intervals cut into serial chunks, and the `ppm_decode` block's release logic.
//!
//! Input: a control byte (channel count 1..=16, chunking seed) and the byte stream.
//! Properties: no panic; even-sized chunks decode exactly as the whole stream; good
//! frames carry only valid pulse widths; the block's output has the decoder's
//! channel count.
#![no_main]

use dart_blocks::ppm::{MAX_VALID_US, MIN_VALID_US, PpmDecode, PpmDecoder};
use dart_framework::msg::SerialFrame;
use dart_fuzz::{Choices, control};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (ctl, stream) = control(data);
    let channels = usize::from(ctl & 0x0F) + 1;
    let mut c = Choices::new(u64::from(ctl >> 4));
    let even = &stream[..stream.len() & !1];

    let mut whole = PpmDecoder::new(channels);
    let last_whole = whole.push_bytes(even);
    let mut parts = PpmDecoder::new(channels);
    let mut last_parts = None;
    let mut rest = even;
    while !rest.is_empty() {
        let n = (2 * c.range(1, 32)).min(rest.len());
        if let Some(f) = parts.push_bytes(&rest[..n]) {
            assert!(
                f[..channels]
                    .iter()
                    .all(|u| (MIN_VALID_US..=MAX_VALID_US).contains(u))
            );
            last_parts = Some(f);
        }
        rest = &rest[n..];
    }
    assert_eq!(whole.stats, parts.stats);
    assert_eq!(last_whole, last_parts);

    // the block, fed odd and even chunks of at most 64 bytes
    let mut block = PpmDecode::new(channels, c.range(0, 50) as u64);
    let mut now = 0u64;
    let mut rest = stream;
    while !rest.is_empty() {
        let n = c.range(1, 64).min(rest.len());
        let frame = SerialFrame::from_bytes(&rest[..n]).expect("at most 64 bytes");
        rest = &rest[n..];
        now += c.range(0, 20) as u64;
        let input = (c.next_u64() & 7 != 0).then_some(&frame);
        let (out, _) = block.process(input, now);
        if let Some(rc) = out {
            assert_eq!(usize::from(rc.count), channels);
        }
    }
});
