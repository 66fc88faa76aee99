//! `pilot`: the human pilot of a simulated flight. The thesis's procedure (4.6): the
//! pilot takes off and brings the drone in front of the marker, switches to
//! autonomous hovering, then enables the mission. The simulated drone starts in the
//! air, so the pilot holds the sticks centred with the hover throttle, switches the
//! autonomous mode on at `autonomous_at` and the mission at `mission_at`.
//!
//! Output `rc` ([`RcChannels`], columns `rc.us.0`..`rc.us.15`, `rc.count`,
//! `rc.failsafe`), on the channel map [`channel`]: 0 roll, 1 pitch (1500 µs),
//! 2 throttle (1000 + 1000 u µs), 3 yaw rate (1500 µs), 4 autonomous switch, 5 mission
//! switch (2000 µs on, 1000 µs off), other channels 1500 µs. Switch times are converted
//! to ticks in `build` by `BuildContext::ticks`, the nearest tick (t >= at ⇔ tick >=
//! round(at · base_hz)).
//!
//! Parameters: `throttle` (−1 = the hover throttle of `preset`), switch times.
//! No inputs, so nothing to reject.
//!
//! Faults (parameter `faults`, [`crate::fault`], docs/faults.md): `takeover` puts the
//! autonomous switch off during the window (the pilot takes the drone back, sticks
//! centred at the hover throttle, and hands it back at the end); `rx_failsafe` sets
//! `failsafe` on every frame of the window, the SBUS receiver's failsafe flag when it
//! loses the transmitter (channels held at their last values).

use super::airframe::{Airframe, PRESETS};
use super::fault::Schedule;
use dart_framework::block::BuildContext;
use dart_framework::msg::RcChannels;
use dart_framework::msg::channel::{self, AUTONOMOUS, MISSION, THROTTLE, THROTTLE_ZERO_US};
use dart_framework::param::ParamError;
use dart_framework::{Block, BlockSpec, Context, Io, Out, ParamKind, ParamSpec, Params, RateSpec};

const RC: Out<RcChannels> = Out::new(0, "rc", "The pilot's RC channels (µs)");

pub const SPEC: BlockSpec = BlockSpec {
    kind: "pilot",
    doc: "Simulated human pilot: centred sticks, hover throttle, autonomous switch at autonomous_at, \
          mission switch at mission_at (4.6 procedure).",
    inputs: &[],
    outputs: &[RC.spec()],
    params: &[
        ParamSpec::new("preset", ParamKind::Str { choices: PRESETS }, "1")
            .default("\"dart2\"")
            .doc("airframe whose hover throttle the pilot holds"),
        ParamSpec::new(
            "throttle",
            ParamKind::Float {
                min: -1.0,
                max: 1.0,
            },
            "1",
        )
        .default("-1.0")
        .doc("throttle stick 0..1 (-1 = hover throttle of the preset)"),
        ParamSpec::new(
            "autonomous_at",
            ParamKind::Float { min: 0.0, max: 1e6 },
            "s",
        )
        .default("0.0")
        .doc("time the autonomous switch goes on"),
        ParamSpec::new("mission_at", ParamKind::Float { min: 0.0, max: 1e6 }, "s")
            .default("5.0")
            .doc("time the mission switch goes on"),
        ParamSpec::new("channels", ParamKind::Int { min: 6, max: 16 }, "1")
            .default("8")
            .doc("channel count: 8 (PPM) or 16 (SBUS)"),
        super::fault::param("fault windows (docs/faults.md): takeover, rx_failsafe"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build,
    portable: true,
};

/// Fault kinds of the pilot and its receiver (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PilotFault {
    Takeover,
    RxFailsafe,
}

const FAULT_KINDS: &[(&str, PilotFault, nalgebra::Vector3<f64>)] = &[
    (
        "takeover",
        PilotFault::Takeover,
        nalgebra::Vector3::new(0.0, 0.0, 0.0),
    ),
    (
        "rx_failsafe",
        PilotFault::RxFailsafe,
        nalgebra::Vector3::new(0.0, 0.0, 0.0),
    ),
];

/// The pilot.
pub struct Pilot {
    base: RcChannels,
    autonomous_tick: u64,
    mission_tick: u64,
    /// Fault windows.
    pub faults: Schedule<PilotFault>,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let af = Airframe::preset(&p.string("preset")?)
        .ok_or_else(|| ParamError::new("preset", "unknown preset"))?;
    let t = p.f64("throttle")?;
    if t < 0.0 && t != -1.0 {
        return Err(ParamError::new(
            "throttle",
            "must be in [0, 1], or -1 for the hover throttle",
        ));
    }
    let throttle = if t < 0.0 { af.hover_throttle() } else { t };
    let mut pilot = Pilot::new(
        throttle,
        ctx.ticks("autonomous_at", p.f64("autonomous_at")?)?,
        ctx.ticks("mission_at", p.f64("mission_at")?)?,
        p.u32("channels")? as u8,
    );
    pilot.faults = Schedule::from_params(p, ctx, FAULT_KINDS)?;
    Ok(Box::new(pilot))
}

impl Pilot {
    pub fn new(throttle: f64, autonomous_tick: u64, mission_tick: u64, channels: u8) -> Self {
        let mut base = RcChannels {
            count: channels.min(16),
            ..Default::default()
        };
        base.us[THROTTLE] = (THROTTLE_ZERO_US
            + 2.0 * channel::HALF_RANGE_US * throttle.clamp(0.0, 1.0))
        .round() as u16;
        Self {
            base,
            autonomous_tick,
            mission_tick,
            faults: Schedule::default(),
        }
    }

    /// The channels at `tick`.
    pub fn channels(&self, tick: u64) -> RcChannels {
        let mut rc = self.base;
        let takeover = self.faults.active(PilotFault::Takeover, tick).is_some();
        rc.us[AUTONOMOUS] = channel::switch_us(tick >= self.autonomous_tick && !takeover);
        rc.us[MISSION] = channel::switch_us(tick >= self.mission_tick);
        rc.failsafe = self.faults.active(PilotFault::RxFailsafe, tick).is_some();
        rc
    }
}

impl Block for Pilot {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        io.write(RC, self.channels(ctx.tick));
    }
}

#[cfg(test)]
mod tests {
    use super::super::airframe::DART1;
    use super::*;

    #[test]
    fn sticks_and_switches() {
        let p = Pilot::new(DART1.hover_throttle(), 0, 33000 * 5, 8);
        let rc = p.channels(0);
        assert_eq!((rc.us[0], rc.us[1], rc.us[3]), (1500, 1500, 1500));
        assert_eq!(rc.us[2], 1439); // 0.4386 of the throttle range
        assert_eq!((rc.us[AUTONOMOUS], rc.us[MISSION]), (2000, 1000));
        assert_eq!(p.channels(33000 * 5 - 1).us[MISSION], 1000);
        assert_eq!(p.channels(33000 * 5).us[MISSION], 2000);
        assert_eq!(rc.count, 8);
        assert!(!rc.failsafe);
    }

    #[test]
    fn takeover_and_receiver_failsafe_windows() {
        let mut p = Pilot::new(DART1.hover_throttle(), 0, 0, 8);
        let specs: Vec<crate::fault::FaultSpec> = ron::from_str(
            "[(kind: \"takeover\", at: 1.0, duration: 2.0), (kind: \"rx_failsafe\", at: 5.0, duration: 0.5)]",
        )
        .unwrap();
        p.faults = Schedule::new(&specs, 100, FAULT_KINDS).unwrap();
        for k in 0..700 {
            let rc = p.channels(k);
            let auto = rc.us[AUTONOMOUS] == 2000;
            assert_eq!(auto, !(100..300).contains(&k), "{k}");
            assert_eq!(rc.failsafe, (500..550).contains(&k), "{k}");
            assert_eq!((rc.us[0], rc.us[2], rc.us[MISSION]), (1500, 1439, 2000));
        }
    }
}
