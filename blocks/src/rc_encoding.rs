//! `rc_encoding`: the communication thread of 4.4.2 (44 Hz). "To reduce the
//! computational load of the mixer, the attitude set-points are first converted into
//! time intervals (see also Section 3.2.4) and then sent to the other boards."
//!
//! The cyber-pilot's [`AttitudeCommand`] becomes RC channel time intervals in µs, in
//! the same form as the pilot's receiver (3.2.4), on the project's channel map
//! ([`channel`]: 0 roll, 1 pitch, 2 throttle, 3 yaw rate, 4 autonomous and 5 mission
//! switches; centre 1500 µs, ±500 µs full scale):
//!
//! | ch | interval |
//! |---|---|
//! | 0 roll φ (rad) | `1500 + 500 φ / max_angle` |
//! | 1 pitch θ (rad) | `1500 + 500 θ / max_angle` |
//! | 2 thrust T (0..1) | `1000 + 1000 T` |
//! | 3 yaw rate r (rad/s) | `1500 + 500 r / max_yaw_rate` |
//! | 4, 5 switches (echo of `mode`) | 2000 on / 1000 off |
//! | 6, 7 unused | 1500 |
//!
//! Each value is rounded to the nearest µs (`f64::round`, deterministic) and clamped
//! to `min_us..=max_us`; clamps are counted. Channels 4 and 5 are informative only:
//! the hybrid mixer decodes the flight mode from the *pilot's* switches. Pitch grows
//! with nose up: a real flight controller needs that channel reversed ([`channel`]).
//!
//! Ports: input `command` ([`AttitudeCommand`], required, latest sample read each
//! release), `mode` ([`FlightMode`], optional); output `rc` ([`RcChannels`], 8
//! channels). The latest command is re-encoded at every release (the thesis's 44 Hz
//! thread sends each 22 Hz control sample twice), but only while it is younger than
//! `command_timeout` (publication tick vs `ctx.tick`; seconds to ticks by
//! `BuildContext::timeout_ticks`, the nearest tick) and not stale (`Io::is_stale`: two
//! control periods without a command): a cyber-pilot that stops (or never starts)
//! makes this block silent, so that the mixer's cyber-pilot timeout
//! (3.2.6) sees it instead of receiving the last command for ever.
//!
//! Parameters: `max_angle` (deg, full-scale roll/pitch), `max_yaw_rate` (deg/s,
//! full-scale yaw rate), `min_us`/`max_us` (µs, clamp range), `safe_throttle_us` (µs),
//! `command_timeout` (s).
//!
//! Safe behaviour: a command with any non-finite field is rejected and counted; the
//! block then publishes neutral channels (roll/pitch/yaw 1500 µs, throttle
//! `safe_throttle_us`, which should be set near the hover throttle) until a finite
//! command arrives.

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::channel::{
    self, AUTONOMOUS, CENTRE_US, HALF_RANGE_US, MISSION, PITCH, ROLL, THROTTLE, THROTTLE_ZERO_US,
    YAW,
};
use dart_framework::msg::{AttitudeCommand, FlightMode, Health, RcChannels};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

/// Channels sent by the encoder (PPM carries 8).
pub const ENCODED_CHANNELS: u8 = 8;

const COMMAND: In<AttitudeCommand> =
    In::new(0, "command", "Attitude/thrust set-point of the cyber-pilot").required();
const MODE: In<FlightMode> = In::new(1, "mode", "Flight mode, echoed on channels 4 and 5");
const RC: Out<RcChannels> = Out::new(0, "rc", "RC channel intervals, µs");
const STALE: Counter = Counter::new(
    0,
    "stale",
    "releases with a command older than command_timeout (nothing sent)",
);
const REJECTED: Counter = Counter::new(
    1,
    "rejected",
    "commands with a non-finite field (neutral channels sent)",
);
const CLAMPED: Counter = Counter::new(2, "clamped", "channel values clamped to min_us..=max_us");
const HEALTH: Out<Health> = Out::health(1, &[STALE.spec(), REJECTED.spec(), CLAMPED.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "rc_encoding",
    doc: "Communication thread (4.4.2): attitude set-points converted into RC channel time \
          intervals in µs (3.2.4), ch0 roll, ch1 pitch, ch2 throttle, ch3 yaw rate, \
          centre 1500 ± 500 full scale; clamped; non-finite command -> neutral channels.",
    inputs: &[COMMAND.spec(), MODE.spec()],
    outputs: &[RC.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "max_angle",
            ParamKind::Float {
                min: 1.0,
                max: 90.0,
            },
            "deg",
        )
        .default("30.0")
        .doc("roll/pitch at full scale (±500 µs)"),
        ParamSpec::new(
            "max_yaw_rate",
            ParamKind::Float {
                min: 1.0,
                max: 2000.0,
            },
            "deg/s",
        )
        .default("200.0")
        .doc("yaw rate at full scale (±500 µs)"),
        ParamSpec::new(
            "min_us",
            ParamKind::Int {
                min: 800,
                max: 1499,
            },
            "us",
        )
        .default("1000")
        .doc("lowest interval sent"),
        ParamSpec::new(
            "max_us",
            ParamKind::Int {
                min: 1501,
                max: 2200,
            },
            "us",
        )
        .default("2000")
        .doc("highest interval sent"),
        ParamSpec::new(
            "safe_throttle_us",
            ParamKind::Int {
                min: 800,
                max: 2200,
            },
            "us",
        )
        .default("1500")
        .doc("throttle sent after a non-finite command (set near hover)"),
        ParamSpec::new(
            "command_timeout",
            ParamKind::Float {
                min: 0.001,
                max: 10.0,
            },
            "s",
        )
        .default("0.1")
        .doc("a command older than this is not sent any more"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build,
    portable: true,
};

/// The set-point to time-interval converter.
#[derive(Clone, Debug)]
pub struct RcEncoding {
    max_angle_rad: f64,
    max_yaw_rate_rad_s: f64,
    min_us: u16,
    max_us: u16,
    safe_throttle_us: u16,
    command_timeout_ticks: Tick,
    /// Releases with a command older than `command_timeout` (nothing sent).
    pub stale: u64,
    /// Commands rejected because a field was not finite.
    pub rejected: u64,
    /// Channel values clamped to `min_us..=max_us`.
    pub clamped: u64,
    /// The last command was rejected: neutral channels are being sent.
    pub holding_neutral: bool,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let us = |name: &str| -> Result<u16, ParamError> {
        u16::try_from(p.i64(name)?).map_err(|_| ParamError::new(name, "does not fit in u16"))
    };
    let (min_us, max_us) = (us("min_us")?, us("max_us")?);
    let safe = us("safe_throttle_us")?;
    if !(min_us..=max_us).contains(&safe) {
        return Err(ParamError::new(
            "safe_throttle_us",
            format!("must lie in min_us..=max_us ({min_us}..={max_us})"),
        ));
    }
    let mut e = RcEncoding::new(
        p.f64("max_angle")?,
        p.f64("max_yaw_rate")?,
        min_us,
        max_us,
        safe,
    );
    e.command_timeout_ticks = ctx.timeout_ticks("command_timeout", p.f64("command_timeout")?)?;
    Ok(Box::new(e))
}

impl RcEncoding {
    /// `max_angle` in degrees, `max_yaw_rate` in deg/s (the parameter units).
    pub fn new(
        max_angle_deg: f64,
        max_yaw_rate_deg_s: f64,
        min_us: u16,
        max_us: u16,
        safe_throttle_us: u16,
    ) -> Self {
        Self {
            max_angle_rad: max_angle_deg.to_radians(),
            max_yaw_rate_rad_s: max_yaw_rate_deg_s.to_radians(),
            min_us,
            max_us,
            safe_throttle_us,
            command_timeout_ticks: Tick::MAX,
            stale: 0,
            rejected: 0,
            clamped: 0,
            holding_neutral: false,
        }
    }

    fn interval_us(&mut self, v: f64) -> u16 {
        let r = v.round();
        let (lo, hi) = (f64::from(self.min_us), f64::from(self.max_us));
        if r < lo {
            self.clamped += 1;
            self.min_us
        } else if r > hi {
            self.clamped += 1;
            self.max_us
        } else {
            r as u16
        }
    }

    /// Neutral channels: centre sticks, throttle at the safe value.
    pub fn neutral(&self) -> RcChannels {
        let mut rc = RcChannels {
            count: ENCODED_CHANNELS,
            ..RcChannels::default()
        };
        rc.us[THROTTLE] = self.safe_throttle_us;
        rc.us[AUTONOMOUS] = channel::switch_us(false);
        rc.us[MISSION] = channel::switch_us(false);
        rc
    }

    /// Converts one command into channel intervals (3.2.4). A non-finite command
    /// yields the neutral channels and is counted.
    pub fn encode(&mut self, cmd: &AttitudeCommand, mode: Option<&FlightMode>) -> RcChannels {
        let mut rc = self.neutral();
        let finite = cmd.roll.is_finite()
            && cmd.pitch.is_finite()
            && cmd.yaw_rate.is_finite()
            && cmd.thrust.is_finite();
        self.holding_neutral = !finite;
        if finite {
            let c = f64::from(CENTRE_US);
            rc.us[ROLL] = self.interval_us(c + HALF_RANGE_US * cmd.roll / self.max_angle_rad);
            rc.us[PITCH] = self.interval_us(c + HALF_RANGE_US * cmd.pitch / self.max_angle_rad);
            rc.us[THROTTLE] = self.interval_us(THROTTLE_ZERO_US + 2.0 * HALF_RANGE_US * cmd.thrust);
            rc.us[YAW] =
                self.interval_us(c + HALF_RANGE_US * cmd.yaw_rate / self.max_yaw_rate_rad_s);
        } else {
            self.rejected += 1;
        }
        if let Some(m) = mode {
            rc.us[AUTONOMOUS] = channel::switch_us(m.autonomous);
            rc.us[MISSION] = channel::switch_us(m.mission);
        }
        rc
    }
}

impl Block for RcEncoding {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let Some((cmd, stamp)) = io.read_stamped(COMMAND).map(|(c, t)| (*c, t)) else {
            return;
        };
        // too old, or its producer stopped (two of its periods without a command)
        if ctx.tick.saturating_sub(stamp) > self.command_timeout_ticks || io.is_stale(COMMAND) {
            self.stale += 1;
            io.count_to(STALE, self.stale);
            return;
        }
        let mode = io.read(MODE).copied();
        let rc = self.encode(&cmd, mode.as_ref());
        io.write(RC, rc);
        io.count_to(REJECTED, self.rejected);
        io.count_to(CLAMPED, self.clamped);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn enc() -> RcEncoding {
        RcEncoding::new(30.0, 200.0, 1000, 2000, 1500)
    }

    fn cmd(roll: f64, pitch: f64, yaw_rate: f64, thrust: f64) -> AttitudeCommand {
        AttitudeCommand {
            roll,
            pitch,
            yaw_rate,
            thrust,
        }
    }

    #[test]
    fn hand_computed_intervals() {
        let mut e = enc();
        // 15 deg = half of 30 deg -> +250 µs; -10 deg -> -166.67 -> 1333;
        // 100 deg/s of 200 -> +250; thrust 0.45 -> 1450.
        let rc = e.encode(
            &cmd(
                15f64.to_radians(),
                -10f64.to_radians(),
                100f64.to_radians(),
                0.45,
            ),
            None,
        );
        assert_eq!(
            &rc.us[..8],
            &[1750, 1333, 1450, 1750, 1000, 1000, 1500, 1500]
        );
        assert_eq!(rc.count, 8);
        assert!(!rc.failsafe);
        assert_eq!(e.clamped, 0);
    }

    #[test]
    fn full_scale_and_clamps() {
        let mut e = enc();
        let rc = e.encode(
            &cmd(
                30f64.to_radians(),
                -30f64.to_radians(),
                -200f64.to_radians(),
                1.0,
            ),
            None,
        );
        assert_eq!(&rc.us[..4], &[2000, 1000, 2000, 1000]);
        assert_eq!(e.clamped, 0);
        let rc = e.encode(&cmd(1.0, -1.0, 10.0, 1.7), None);
        assert_eq!(&rc.us[..4], &[2000, 1000, 2000, 2000]);
        assert_eq!(e.clamped, 4);
        let rc = e.encode(&cmd(0.0, 0.0, 0.0, -0.2), None);
        assert_eq!(rc.us[THROTTLE], 1000);
        assert_eq!(e.clamped, 5);
    }

    #[test]
    fn mode_is_echoed() {
        let mut e = enc();
        let m = FlightMode {
            autonomous: true,
            mission: false,
        };
        let rc = e.encode(&cmd(0.0, 0.0, 0.0, 0.5), Some(&m));
        assert_eq!(&rc.us[..6], &[1500, 1500, 1500, 1500, 2000, 1000]);
    }

    #[test]
    fn non_finite_gives_neutral_and_counts() {
        let mut e = RcEncoding::new(30.0, 200.0, 1000, 2000, 1420);
        let rc = e.encode(&cmd(f64::NAN, 0.1, 0.0, 0.5), None);
        assert_eq!(&rc.us[..4], &[1500, 1500, 1420, 1500]);
        assert_eq!(e.rejected, 1);
        assert!(e.holding_neutral);
        let rc = e.encode(&cmd(0.0, 0.0, f64::INFINITY, 0.5), None);
        assert_eq!(rc.us[THROTTLE], 1420);
        assert_eq!(e.rejected, 2);
        let rc = e.encode(&cmd(0.0, 0.0, 0.0, 0.6), None);
        assert_eq!(rc.us[THROTTLE], 1600);
        assert!(!e.holding_neutral);
    }

    #[test]
    fn build_rejects_safe_throttle_outside_range() {
        let p = Params::resolve(SPEC.params, &[("safe_throttle_us", "2100")]).unwrap();
        let ctx = BuildContext {
            name: "e".into(),
            rate_hz: 44,
            base_hz: 44,
        };
        assert_eq!(
            (SPEC.build)(&p, &ctx).err().map(|e| e.param),
            Some("safe_throttle_us".to_string())
        );
    }

    proptest! {
        #[test]
        fn always_in_range_and_antisymmetric(
            roll in -2.0f64..2.0, pitch in -2.0f64..2.0, yaw in -10.0f64..10.0,
            thrust in -1.0f64..2.0,
        ) {
            let mut e = enc();
            let a = e.encode(&cmd(roll, pitch, yaw, thrust), None);
            for v in &a.us[..8] {
                prop_assert!((1000..=2000).contains(v));
            }
            // mirror symmetry about the centre (rounding is symmetric except at .5 ties)
            let b = e.encode(&cmd(-roll, -pitch, -yaw, thrust), None);
            for ch in [ROLL, PITCH, YAW] {
                let s = i32::from(a.us[ch]) + i32::from(b.us[ch]);
                prop_assert!((2999..=3001).contains(&s), "ch {} {} {}", ch, a.us[ch], b.us[ch]);
            }
        }
    }
}
