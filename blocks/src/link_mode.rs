//! `link_mode`: the cyber-pilot's flight mode from the mixer's telemetry (3.2.4, 4.4.2),
//! with the companion side of the safe path of 3.2.6.
//!
//! On the drone the pilot's switches are read by the mixer, which reports the decoded
//! [`FlightMode`] in its telemetry ([`MixerTelemetry`], `link_decode.telemetry`). This
//! block republishes it at every release for the blocks that need it (control routine,
//! trajectory, planner, rc_encoding) and makes it **manual** (autonomous and mission off)
//! when:
//! * no telemetry was published for longer than `timeout` seconds (publication tick vs
//!   `ctx.tick`, no clock): the link is silent or unplugged, the serial driver publishes
//!   nothing, and the mixer, which no longer hears the cyber-pilot either, has handed
//!   control back to the pilot; or
//! * the telemetry says the mixer is in cyber-pilot failsafe (`mixer_failsafe`): it is
//!   passing the pilot through, so nothing the cyber-pilot computes is flown.
//!
//! Manual mode holds the controller (neutral command, integrators reset at the next
//! switch-on) and pauses the trajectory, so that when the link comes back the
//! cyber-pilot re-engages bumplessly from where the drone is. Before the first
//! telemetry the mode is manual. Each loss of fresh telemetry counts once in
//! `link_timeouts`.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{FlightMode, Health, MixerTelemetry};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

const TELEMETRY: In<MixerTelemetry> =
    In::new(0, "telemetry", "mixer telemetry (link_decode.telemetry)").required();
const MODE: Out<FlightMode> = Out::new(
    0,
    "mode",
    "the pilot's flight mode; manual when the telemetry is stale or the mixer in failsafe",
);
const LINK_TIMEOUTS: Counter = Counter::new(
    0,
    "link_timeouts",
    "times the telemetry went stale (older than `timeout`): mode forced manual",
);
const HEALTH: Out<Health> = Out::health(1, &[LINK_TIMEOUTS.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "link_mode",
    doc: "Flight mode of the cyber-pilot from the mixer's telemetry (3.2.4): the pilot's \
          switches as the mixer decoded them, republished every release; manual when the \
          telemetry is older than `timeout` (link silent or unplugged: the safe path of 3.2.6) \
          or the mixer reports cyber-pilot failsafe.",
    inputs: &[TELEMETRY.spec()],
    outputs: &[MODE.spec(), HEALTH.spec()],
    params: &[ParamSpec::new(
        "timeout",
        ParamKind::Float {
            min: 0.01,
            max: 10.0,
        },
        "s",
    )
    .default("0.3")
    .doc("telemetry older than this is stale (the mixer sends it at 44 Hz)")],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    portable: true,
    build,
};

/// The `link_mode` block.
#[derive(Clone, Debug)]
pub struct LinkMode {
    timeout: Tick,
    fresh: bool,
    /// Times the telemetry went stale.
    pub timeouts: u64,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(LinkMode::new(
        ctx.timeout_ticks("timeout", p.f64("timeout")?)?,
    )))
}

impl LinkMode {
    pub fn new(timeout_ticks: Tick) -> Self {
        Self {
            timeout: timeout_ticks,
            fresh: false,
            timeouts: 0,
        }
    }

    /// The mode at tick `now` given the latest telemetry and its publication tick.
    pub fn mode(&mut self, now: Tick, latest: Option<(&MixerTelemetry, Tick)>) -> FlightMode {
        let fresh = latest.filter(|(_, t)| now.saturating_sub(*t) <= self.timeout);
        if self.fresh && fresh.is_none() {
            self.timeouts += 1;
        }
        self.fresh = fresh.is_some();
        match fresh {
            Some((t, _)) if !t.mixer_failsafe => t.mode,
            _ => FlightMode::default(),
        }
    }
}

impl Block for LinkMode {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let m = self.mode(ctx.tick, io.read_stamped(TELEMETRY));
        io.write(MODE, m);
        io.count_to(LINK_TIMEOUTS, self.timeouts);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry(autonomous: bool, mission: bool, failsafe: bool) -> MixerTelemetry {
        MixerTelemetry {
            mode: FlightMode {
                autonomous,
                mission,
            },
            mixer_failsafe: failsafe,
            ..MixerTelemetry::default()
        }
    }

    #[test]
    fn fresh_telemetry_gives_its_mode_stale_or_failsafe_gives_manual() {
        // 1000 Hz base, timeout 300 ticks
        let mut b = LinkMode::new(300);
        let manual = FlightMode::default();
        assert_eq!(b.mode(0, None), manual, "nothing heard yet");
        let t = telemetry(true, true, false);
        assert_eq!(b.mode(100, Some((&t, 50))), t.mode);
        // exactly the timeout old: still fresh; one tick more: stale, counted once
        assert_eq!(b.mode(350, Some((&t, 50))), t.mode);
        assert_eq!(b.mode(351, Some((&t, 50))), manual);
        assert_eq!(b.mode(400, Some((&t, 50))), manual);
        assert_eq!(b.timeouts, 1);
        // the link is back, but the mixer is still in failsafe: manual, not a timeout
        let f = telemetry(true, true, true);
        assert_eq!(b.mode(500, Some((&f, 490))), manual);
        assert_eq!(b.mode(520, Some((&t, 510))), t.mode);
        assert_eq!(b.timeouts, 1);
    }

    #[test]
    fn the_block_counts_timeouts_on_its_health_output() {
        let mut h =
            dart_framework::testing::BlockHarness::new(&SPEC, &[("timeout", "0.05")], 44).unwrap();
        h.set_input(0, telemetry(true, false, false));
        h.step();
        assert_eq!(
            h.written::<FlightMode>(0).copied().map(|m| m.autonomous),
            Some(true)
        );
        // 0.05 s at 44 Hz is 2.2 ticks, the nearest 2 (BuildContext::timeout_ticks, the
        // project's one seconds-to-ticks rule): tick 2 is fresh, tick 3 stale
        for _ in 0..2 {
            h.step();
        }
        assert_eq!(
            h.written::<FlightMode>(0).copied().map(|m| m.autonomous),
            Some(true)
        );
        h.step();
        assert_eq!(
            h.written::<FlightMode>(0).copied(),
            Some(FlightMode::default())
        );
        assert_eq!(h.written::<Health>(1).map(|x| x.counts[0]), Some(1));
    }
}
