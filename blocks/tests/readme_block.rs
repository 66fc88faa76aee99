//! `lowpass`: a first-order low-pass filter on a scalar, the backward-Euler step of
//! τ ẏ + y = x: y_k = y_{k−1} + α (x_k − y_{k−1}) with α = T / (τ + T). The first sample
//! sets y. Non-finite samples are skipped and counted on the `health` output.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{Health, Scalar};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};

// One declaration per port: index, name, message type, required-ness, doc.
const X: In<Scalar> = In::new(0, "x", "input sample").required();
const Y: Out<Scalar> = Out::new(0, "y", "filtered value");
const NON_FINITE: Counter = Counter::new(0, "non_finite", "NaN or infinite samples (skipped)");
const HEALTH: Out<Health> = Out::health(1, &[NON_FINITE.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "lowpass",
    doc: "First-order low-pass filter on a scalar: y += T/(tau + T) (x - y).",
    inputs: &[X.spec()],
    outputs: &[Y.spec(), HEALTH.spec()],
    params: &[ParamSpec::new(
        "tau",
        ParamKind::Float {
            min: 0.0,
            max: 100.0,
        },
        "s",
    )
    .default("0.1")
    .doc("time constant τ")],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 200,
    build,
    portable: true,
};

pub struct Lowpass {
    alpha: f64,
    y: Option<f64>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let t = ctx.period_s();
    Ok(Box::new(Lowpass {
        alpha: t / (p.f64("tau")? + t),
        y: None,
    }))
}

impl Block for Lowpass {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let Some(x) = io.fresh(X).map(|s| s.value) else {
            return; // no new sample: the last output stays published
        };
        if !x.is_finite() {
            io.count(NON_FINITE);
            return;
        }
        let y = match self.y {
            Some(y) => y + self.alpha * (x - y),
            None => x,
        };
        self.y = Some(y);
        io.write(Y, Scalar { value: y });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::testing::BlockHarness;

    #[test]
    fn steps_towards_the_input_and_counts_garbage() {
        // tau = 0.9 s at 10 Hz: alpha = 0.1 / (0.9 + 0.1) = 0.1
        let mut h = BlockHarness::new(&SPEC, &[("tau", "0.9")], 10).unwrap();
        h.set_input(0, Scalar { value: 0.0 });
        h.step(); // the first sample sets y = 0
        h.set_input(0, Scalar { value: 10.0 });
        h.step(); // y = 0 + 0.1 (10 - 0)
        let y = h.written::<Scalar>(0).map(|s| s.value).unwrap();
        assert!((y - 1.0).abs() < 1e-12, "{y}");
        h.set_input(0, Scalar { value: f64::NAN });
        h.step();
        assert!(h.written::<Scalar>(0).is_none());
        assert_eq!(h.written::<Health>(1).map(|c| c.counts[0]), Some(1));
    }
}
