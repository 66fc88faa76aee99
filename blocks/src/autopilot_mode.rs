//! `autopilot_mode`: the cyber-pilot's flight mode when a PX4 or ArduPilot flight
//! controller flies it over MAVLink (the `mavlink_autopilot` driver), so that the
//! pilot's mode switch on the autopilot is the override.
//!
//! The autopilot follows `SET_ATTITUDE_TARGET` only while armed in PX4 `OFFBOARD` or
//! ArduCopter `GUIDED` / `GUIDED_NOGPS` (`AutopilotStatus.offboard`); the pilot takes
//! over by flipping the mode switch to a manual mode. The block publishes, at every
//! release:
//! * `autonomous` = the status is fresh (published within `timeout` seconds: the driver
//!   publishes at least at every autopilot heartbeat, 1 Hz) **and** connected, armed and
//!   offboard. Off, the control routine holds (neutral command, integrators reset at the
//!   next switch-on: bumpless) and the commands it still sends are ignored by the
//!   autopilot (PX4 needs the stream to *enter* OFFBOARD, so the driver keeps sending);
//! * `mission` = autonomous without interruption for at least `mission_delay` seconds:
//!   the drone first holds where it was when the pilot handed over, then the mission
//!   (the supervisor's gates, the trajectory) starts. A switch-back resets the delay.
//!
//! Each loss of a fresh status counts once in `status_timeouts`; each hand-back by the
//! pilot (autonomous on → off while the status is fresh) in `hand_backs`.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{AutopilotStatus, FlightMode, Health};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

const STATUS: In<AutopilotStatus> = In::new(
    0,
    "status",
    "the autopilot's status (mavlink_autopilot.status)",
)
.required();
const MODE: Out<FlightMode> = Out::new(
    0,
    "mode",
    "autonomous while armed in offboard / guided; mission after mission_delay of it",
);
const STATUS_TIMEOUTS: Counter = Counter::new(
    0,
    "status_timeouts",
    "times the status went stale (older than `timeout`): mode forced manual",
);
const HAND_BACKS: Counter = Counter::new(
    1,
    "hand_backs",
    "times the autopilot left the offboard mode (the pilot's switch) or disarmed",
);
const HEALTH: Out<Health> = Out::health(1, &[STATUS_TIMEOUTS.spec(), HAND_BACKS.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "autopilot_mode",
    doc: "Flight mode of the cyber-pilot on a MAVLink autopilot: autonomous while the \
          status is fresh and the autopilot is connected, armed and in the mode that follows \
          us (PX4 OFFBOARD, ArduCopter GUIDED_NOGPS); mission after `mission_delay` s of it. \
          The pilot's mode switch hands control back.",
    inputs: &[STATUS.spec()],
    outputs: &[MODE.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "timeout",
            ParamKind::Float {
                min: 0.05,
                max: 60.0,
            },
            "s",
        )
        .default("2.5")
        .doc("a status older than this is stale (the driver publishes at every 1 Hz heartbeat at least)"),
        ParamSpec::new(
            "mission_delay",
            ParamKind::Float {
                min: 0.0,
                max: 600.0,
            },
            "s",
        )
        .default("2.0")
        .doc("continuous autonomy before the mission starts (0: at once)"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    portable: true,
    build,
};

/// The `autopilot_mode` block.
#[derive(Clone, Debug)]
pub struct AutopilotMode {
    timeout: Tick,
    delay: Tick,
    fresh: bool,
    /// Tick since which the vehicle has been autonomous without interruption.
    since: Option<Tick>,
    pub status_timeouts: u64,
    pub hand_backs: u64,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let delay = p.f64("mission_delay")?;
    Ok(Box::new(AutopilotMode::new(
        ctx.timeout_ticks("timeout", p.f64("timeout")?)?,
        if delay > 0.0 {
            ctx.timeout_ticks("mission_delay", delay)?
        } else {
            0
        },
    )))
}

impl AutopilotMode {
    pub fn new(timeout_ticks: Tick, mission_delay_ticks: Tick) -> Self {
        Self {
            timeout: timeout_ticks,
            delay: mission_delay_ticks,
            fresh: false,
            since: None,
            status_timeouts: 0,
            hand_backs: 0,
        }
    }

    /// The mode at tick `now` given the latest status and its publication tick.
    pub fn mode(&mut self, now: Tick, latest: Option<(&AutopilotStatus, Tick)>) -> FlightMode {
        let fresh = latest.filter(|(_, t)| now.saturating_sub(*t) <= self.timeout);
        if self.fresh && fresh.is_none() {
            self.status_timeouts += 1;
        }
        self.fresh = fresh.is_some();
        let autonomous = fresh.is_some_and(|(s, _)| s.connected && s.armed && s.offboard);
        match (autonomous, self.since) {
            (true, None) => self.since = Some(now),
            (false, Some(_)) => {
                if self.fresh {
                    self.hand_backs += 1;
                }
                self.since = None;
            }
            _ => {}
        }
        FlightMode {
            autonomous,
            mission: self
                .since
                .is_some_and(|s| now.saturating_sub(s) >= self.delay),
        }
    }
}

impl Block for AutopilotMode {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let m = self.mode(ctx.tick, io.read_stamped(STATUS));
        io.write(MODE, m);
        io.count_to(STATUS_TIMEOUTS, self.status_timeouts);
        io.count_to(HAND_BACKS, self.hand_backs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(connected: bool, armed: bool, offboard: bool) -> AutopilotStatus {
        AutopilotStatus {
            connected,
            armed,
            offboard,
            ..AutopilotStatus::default()
        }
    }

    #[test]
    fn autonomy_needs_all_three_and_the_mission_waits_for_the_delay() {
        // timeout 100 ticks, mission after 50
        let mut b = AutopilotMode::new(100, 50);
        let on = status(true, true, true);
        for s in [
            status(false, true, true),
            status(true, false, true),
            status(true, true, false),
        ] {
            assert!(!b.mode(0, Some((&s, 0))).autonomous, "{s:?}");
        }
        let m = b.mode(10, Some((&on, 10)));
        assert!(m.autonomous && !m.mission);
        assert!(!b.mode(59, Some((&on, 10))).mission);
        assert!(
            b.mode(60, Some((&on, 10))).mission,
            "50 ticks after engaging"
        );
        // the pilot flips the switch: offboard off -> manual, a hand-back, delay reset
        let off = status(true, true, false);
        assert_eq!(b.mode(70, Some((&off, 70))), FlightMode::default());
        assert_eq!(b.hand_backs, 1);
        let m = b.mode(80, Some((&on, 80)));
        assert!(m.autonomous && !m.mission, "the delay starts again");
        // the driver stops publishing: stale after 100 ticks, counted once
        assert!(b.mode(180, Some((&on, 80))).autonomous);
        assert_eq!(b.mode(181, Some((&on, 80))), FlightMode::default());
        assert_eq!(b.mode(200, Some((&on, 80))), FlightMode::default());
        assert_eq!((b.status_timeouts, b.hand_backs), (1, 1));
        // no delay: the mission starts with autonomy
        let mut b = AutopilotMode::new(100, 0);
        assert!(b.mode(5, Some((&on, 5))).mission);
    }
}
