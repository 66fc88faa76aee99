//! `hover`: the simplest trajectory of 4.6, a fixed point with zero velocity
//! ("a flying mode where the reference trajectory is a point and the velocity
//! profile is constantly equal to zero").
//!
//! Output `setpoint`: [`Setpoint`] in the fixed frame (x horizontal, y altitude,
//! z distance from the marker), heading ψ_d^f.

use dart_framework::block::BuildContext;
use dart_framework::msg::Setpoint;
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, Io, Out, ParamKind, ParamSpec, Params, RateSpec};
use nalgebra::Vector3;

const SETPOINT: Out<Setpoint> = Out::new(0, "setpoint", "Set-point, fixed frame");

pub const SPEC: BlockSpec = BlockSpec {
    kind: "hover",
    doc: "Hover set-point: a fixed point and heading in the fixed frame, zero velocity (4.6).",
    inputs: &[],
    outputs: &[SETPOINT.spec()],
    params: &[
        ParamSpec::new(
            "p_fixed",
            ParamKind::Vec3 {
                min: -100.0,
                max: 100.0,
            },
            "m",
        )
        .default("(0.0, 0.0, 4.0)")
        .doc("hover point: x horizontal, y altitude, z distance from the marker"),
        ParamSpec::new(
            "psi",
            ParamKind::Float {
                min: -std::f64::consts::PI,
                max: std::f64::consts::PI,
            },
            "rad",
        )
        .default("0.0")
        .doc("desired heading ψ_d^f (0 faces the marker)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 22,
    build,
    portable: true,
};

/// The hover block.
pub struct Hover {
    setpoint: Setpoint,
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(Hover::new(p.vec3("p_fixed")?, p.f64("psi")?)))
}

impl Hover {
    pub fn new(p_fixed: Vector3<f64>, psi: f64) -> Self {
        Self {
            setpoint: Setpoint {
                p_fixed,
                v_fixed: Vector3::zeros(),
                psi,
            },
        }
    }
}

impl Block for Hover {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        io.write(SETPOINT, self.setpoint);
    }
}
