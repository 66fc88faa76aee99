//! `mixer_telemetry`: the telemetry a mixer running as a graph on a Linux board sends
//! up the mixer link (3.4.4): the flight mode it decoded from the pilot's switches and
//! its cyber-pilot failsafe and buzzer state (`hybrid_mixer.mode`, `hybrid_mixer.status`),
//! for `link_encode.telemetry`, so that the high-level board's `link_mode` sees what the
//! Teensy's firmware would report.
//!
//! Published at every release once a mode has been received (the telemetry rate is the
//! block's rate). A Linux mixer reads neither a battery voltage nor the flight
//! controller's attitude: `battery_v`, `roll`, `pitch` and `yaw` are 0 (the fields the
//! high-level board uses are the mode and the failsafe flags).

use dart_framework::block::BuildContext;
use dart_framework::msg::{FlightMode, MixerStatus, MixerTelemetry};
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, In, Io, Out, Params, RateSpec};

const MODE: In<FlightMode> = In::new(
    0,
    "mode",
    "flight mode from the pilot's switches (hybrid_mixer.mode)",
)
.required();
const STATUS: In<MixerStatus> = In::new(
    1,
    "status",
    "failsafe and buzzer (hybrid_mixer.status); unwired: both off",
);
const TELEMETRY: Out<MixerTelemetry> = Out::new(
    0,
    "telemetry",
    "telemetry up the mixer link (link_encode.telemetry)",
);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "mixer_telemetry",
    doc: "Telemetry of a Linux mixer (3.4.4): the hybrid mixer's flight mode and its \
          cyber-pilot failsafe and buzzer flags, for link_encode; battery and attitude 0 (not \
          measured by a Linux mixer).",
    inputs: &[MODE.spec(), STATUS.spec()],
    outputs: &[TELEMETRY.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    portable: true,
    build,
};

/// The `mixer_telemetry` block.
#[derive(Clone, Copy, Debug, Default)]
pub struct MixerTelemetryBlock;

fn build(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(MixerTelemetryBlock))
}

/// The telemetry of a mode and an optional status.
pub fn telemetry(mode: FlightMode, status: Option<&MixerStatus>) -> MixerTelemetry {
    MixerTelemetry {
        mode,
        mixer_failsafe: status.is_some_and(|s| s.failsafe),
        buzzer: status.is_some_and(|s| s.buzzer),
        ..MixerTelemetry::default()
    }
}

impl Block for MixerTelemetryBlock {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        if let Some(mode) = io.read(MODE).copied() {
            let t = telemetry(mode, io.read(STATUS));
            io.write(TELEMETRY, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_and_flags_reach_the_telemetry() {
        let mode = FlightMode {
            autonomous: true,
            mission: false,
        };
        let st = MixerStatus {
            failsafe: true,
            buzzer: true,
            ..MixerStatus::default()
        };
        let t = telemetry(mode, Some(&st));
        assert_eq!((t.mode, t.mixer_failsafe, t.buzzer), (mode, true, true));
        assert_eq!((t.battery_v, t.roll, t.pitch, t.yaw), (0.0, 0.0, 0.0, 0.0));
        let t = telemetry(mode, None);
        assert!(!t.mixer_failsafe && !t.buzzer);
        // round trip through the mixer link's codec: what link_mode will read
        let mut out = [0u8; 64];
        let n = crate::mixer_link::encode(
            &crate::mixer_link::LinkMessage::Telemetry { seq: 0, t },
            &mut out,
        )
        .unwrap();
        let mut d = crate::mixer_link::LinkDecoder::new();
        let mut got = None;
        d.push_bytes(&out[..n], |m| got = Some(m));
        assert_eq!(
            got,
            Some(crate::mixer_link::LinkMessage::Telemetry { seq: 0, t })
        );
    }
}
