//! `link_fault`: a serial wire with faults (docs/faults.md), placed between
//! `link_encode` and `link_decode` of the mixer link (`dart sim --fault link-loss@T`
//! inserts the three). It forwards every fresh [`SerialFrame`] unchanged, except in
//! its fault windows (parameter `faults`, [`crate::fault`]):
//!
//! * `loss`: nothing is forwarded (a cut wire, a dead UART);
//! * `corrupt`: each frame is corrupted with probability `value.x` (default 1.0) by
//!   flipping one bit, byte and bit drawn uniformly from the block's generator (EMI on
//!   the wire); the decoder's CRC must reject it.
//!
//! Outside the windows the block draws no random number. Nothing to reject: any byte
//! string is a valid input.

use super::fault::Schedule;
use dart_framework::block::BuildContext;
use dart_framework::msg::SerialFrame;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, In, Io, Out, Params, RateSpec};
use nalgebra::Vector3;
use rand::Rng;

const INPUT: In<SerialFrame> = In::new(0, "input", "Bytes sent on the wire").required();
const OUTPUT: Out<SerialFrame> = Out::new(0, "output", "Bytes received at the other end");

pub const SPEC: BlockSpec = BlockSpec {
    kind: "link_fault",
    doc: "Simulated serial wire with faults: forwards fresh frames; loss drops them, corrupt \
          flips one random bit of a frame with probability value.x (docs/faults.md).",
    inputs: &[INPUT.spec()],
    outputs: &[OUTPUT.spec()],
    params: &[super::fault::param(
        "fault windows (docs/faults.md): loss, corrupt (value.x = probability per frame)",
    )],
    rates: RateSpec::Range {
        min: 1,
        max: 100_000,
    },
    default_rate: 1000,
    build,
    portable: true,
};

/// Fault kinds of the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkFault {
    Loss,
    Corrupt,
}

const FAULT_KINDS: &[(&str, LinkFault, Vector3<f64>)] = &[
    ("loss", LinkFault::Loss, Vector3::new(0.0, 0.0, 0.0)),
    ("corrupt", LinkFault::Corrupt, Vector3::new(1.0, 0.0, 0.0)),
];

/// The wire.
pub struct LinkFaultBlock {
    pub faults: Schedule<LinkFault>,
    /// Frames dropped by `loss`.
    pub dropped: u64,
    /// Frames corrupted by `corrupt`.
    pub corrupted: u64,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(LinkFaultBlock {
        faults: Schedule::from_params(p, ctx, FAULT_KINDS)?,
        dropped: 0,
        corrupted: 0,
    }))
}

impl LinkFaultBlock {
    /// What arrives at the far end of `frame`, sent at `tick`.
    pub fn transfer(
        &mut self,
        mut frame: SerialFrame,
        tick: u64,
        rng: &mut impl Rng,
    ) -> Option<SerialFrame> {
        if self.faults.active(LinkFault::Loss, tick).is_some() {
            self.dropped += 1;
            return None;
        }
        let n = usize::from(frame.len).min(frame.data.0.len());
        if let Some(w) = self.faults.active(LinkFault::Corrupt, tick)
            && n > 0
            && rng.random::<f64>() < w.value.x
        {
            let byte = rng.random_range(0..n);
            let bit = rng.random_range(0..8u32);
            if let Some(b) = frame.data.0.get_mut(byte) {
                *b ^= 1 << bit;
            }
            self.corrupted += 1;
        }
        Some(frame)
    }
}

impl Block for LinkFaultBlock {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let Some(f) = io.fresh(INPUT).copied() else {
            return;
        };
        if let Some(out) = self.transfer(f, ctx.tick, ctx.rng) {
            io.write(OUTPUT, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_blocks::mixer_link::{LinkDecoder, LinkEncode};
    use dart_framework::msg::RcChannels;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn block(faults: &str) -> LinkFaultBlock {
        let specs: Vec<crate::fault::FaultSpec> = ron::from_str(faults).unwrap();
        LinkFaultBlock {
            faults: Schedule::new(&specs, 100, FAULT_KINDS).unwrap(),
            dropped: 0,
            corrupted: 0,
        }
    }

    #[test]
    fn loss_drops_and_corruption_is_caught_by_the_crc() {
        let mut b = block(
            "[(kind: \"loss\", at: 0.1, duration: 0.1), (kind: \"corrupt\", at: 0.3, duration: 0.5)]",
        );
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let rc = RcChannels {
            us: [1500; 16],
            count: 8,
            failsafe: false,
        };
        let mut dec = LinkDecoder::default();
        let mut enc = LinkEncode::default();
        let mut got = 0;
        for k in 0..80u64 {
            let frame = enc.encode(Some(&rc), None, None);
            let out = b.transfer(frame, k, &mut rng);
            match k {
                10..20 => assert!(out.is_none(), "{k}"),
                30..80 => {
                    let out = out.unwrap();
                    let diff: u32 = out
                        .bytes()
                        .iter()
                        .zip(frame.bytes())
                        .map(|(a, b)| (a ^ b).count_ones())
                        .sum();
                    assert_eq!(diff, 1, "{k}: one bit flipped");
                    dec.push_bytes(out.bytes(), |_| got += 1);
                }
                _ => assert_eq!(out, Some(frame), "{k}"),
            }
        }
        assert_eq!((b.dropped, b.corrupted), (10, 50));
        assert_eq!(got, 0, "every single-bit error is rejected");
        // each corrupted frame is rejected (CRC, length) or not even recognised (sync)
        assert!(
            dec.stats.bad_frames + dec.stats.bytes_skipped >= 50,
            "{:?}",
            dec.stats
        );
    }
}
