//! `hybrid_mixer`: the mid-level board's logic of Fig. 3.3 ("Hybrid Mode", 3.2.4) with
//! the cyber-pilot failsafe and buzzer of 3.2.6 / 3.4.5.
//!
//! The thesis: "The PPM signal is decoded in a vector of time intervals [...] the
//! autonomous contribute is already coded as time intervals by the Raspberry PI [...]
//! we sum together the time intervals coming respectively from the manual PPM signal
//! and the autonomous contribute, by also taking into account their sign. The
//! resulting time intervals are finally re-encoded". The buzzer "generates an acoustic
//! signal if the Raspberry board fails during autonomous flight mode".
//!
//! **Mixing** (µs, channel map [`channel`]: 0 roll, 1 pitch, 2 throttle, 3 yaw):
//! * autonomous (pilot switch ch4 > 1700 µs, cyber-pilot alive):
//!   `out_k = pilot_k + (auto_k − 1500)` for roll, pitch, yaw: the cyber-pilot's
//!   signed contribution is added to the pilot's sticks, so the pilot can still
//!   correct ("rectification of possible anomalous behaviors").
//! * throttle, parameter `throttle_mix`. The thesis's literal rule ("sum, with sign")
//!   only makes sense for throttle if the cyber-pilot's throttle is itself a signed
//!   deviation around mid-stick; our `AttitudeCommand.thrust` is an *absolute*
//!   collective (0..1 -> 1000..2000 µs), so the default is:
//!   - `"offset"` (default): `out = auto + (pilot − pilot_at_engage)`, where
//!     `pilot_at_engage` is the pilot's throttle when the autonomous contribution was
//!     (re-)engaged: the cyber-pilot flies the absolute thrust, the pilot's stick
//!     movement since engagement is a signed correction, and leaving the stick where
//!     it was adds nothing.
//!   - `"centre"`: `out = pilot + (auto − 1500)` (the thesis's rule applied to every
//!     channel; for a cyber-pilot whose thrust is a deviation around 0.5).
//!   - `"auto"`: `out = auto` (no pilot throttle correction).
//! * channels 4.. (switches, aux) always come from the pilot.
//! * every mixed channel is clamped to `min_us..=max_us` (1000..2000).
//! * manual mode: the pilot's frame is passed through unchanged.
//!
//! **Cyber-pilot failsafe** (3.2.6). A cyber-pilot frame is *received* when the
//! publication tick of input `auto` changes (`io.read_stamped`) and the frame is
//! plausible (≥ 4 channels, channels 0..3 within 700..2300 µs, no failsafe flag);
//! implausible frames are counted as bad and ignored. When the last received frame is
//! older than `timeout` seconds (the nearest tick, at least one: `BuildContext::timeout_ticks`; measured with
//! `ctx.tick`, no clock), the mixer enters failsafe: it passes the pilot's commands
//! through and raises the buzzer flag while the pilot's autonomous switch is on. It
//! starts in failsafe (no frame yet). **Hysteresis**: it leaves failsafe only after
//! `recover_frames` consecutive received frames, each within the timeout. With
//! `latch = true` a failsafe that happens in autonomous mode additionally keeps the
//! cyber-pilot out until the pilot switches autonomy off and on again (the buzzer
//! stays on meanwhile).
//!
//! **Pilot RC failsafe.** When the pilot's frame carries `failsafe` (SBUS flag), or no
//! valid pilot frame arrived for `pilot_timeout` seconds, the mixer reports
//! `status.pilot_failsafe`, forces the flight mode to manual (the cyber-pilot must not
//! fly without a pilot able to take over), and passes the last pilot frame through
//! with `failsafe = true`, so that the flight controller's own failsafe (Betaflight
//! stage 1/2; for PPM output `ppm_encode` stops sending frames) takes over. Before
//! the first valid pilot frame the mixer publishes no `rc` and no `mode`, only
//! `status`: the flight controller then sees no signal at all.
//!
//! Ports: inputs `pilot` ([`RcChannels`], required, from the RC receiver decoder),
//! `auto` ([`RcChannels`], optional, from `rc_encoding` / `link_decode`); outputs `rc`
//! ([`RcChannels`] to the flight controller), `mode` ([`FlightMode`]: ch4 autonomous,
//! ch5 mission, > 1700 µs = on), `status` ([`MixerStatus`]).

use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::channel::{self, CENTRE_US, PITCH, ROLL, THROTTLE, YAW};
use dart_framework::msg::{FlightMode, Health, MixerStatus, RcChannels};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Tick,
};

/// Plausible range of an input channel, µs (PPM decoders accept the same).
pub const PLAUSIBLE_MIN_US: u16 = 700;
/// Plausible range of an input channel, µs.
pub const PLAUSIBLE_MAX_US: u16 = 2300;

const PILOT: In<RcChannels> =
    In::new(0, "pilot", "Pilot's RC channels from the receiver").required();
const AUTO: In<RcChannels> = In::new(
    1,
    "auto",
    "Cyber-pilot's channels (rc_encoding / link_decode)",
);
const RC: Out<RcChannels> = Out::new(0, "rc", "Mixed channels to the flight controller, µs");
const MODE: Out<FlightMode> = Out::new(
    1,
    "mode",
    "Flight mode from the pilot's switches (ch4, ch5)",
);
const STATUS: Out<MixerStatus> = Out::new(2, "status", "Failsafe, buzzer and frame counters");
const BAD_FRAMES: Counter = Counter::new(
    0,
    "bad_frames",
    "frames rejected: wrong channel count or a channel outside the plausible range (also `status.bad_frames`)",
);
const HEALTH: Out<Health> = Out::health(3, &[BAD_FRAMES.spec()]);

pub const SPEC: BlockSpec = BlockSpec {
    kind: "hybrid_mixer",
    doc: "Mid-level mixer (Fig. 3.3, Hybrid Mode): in autonomous mode adds the cyber-pilot's \
          signed time intervals to the pilot's (roll/pitch/yaw: pilot + auto - 1500; throttle \
          per `throttle_mix`), clamps to 1000..2000 µs; manual: pilot passed through; \
          cyber-pilot timeout -> pilot passed through + buzzer (3.2.6).",
    inputs: &[PILOT.spec(), AUTO.spec()],
    outputs: &[RC.spec(), MODE.spec(), STATUS.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "timeout",
            ParamKind::Float {
                min: 0.01,
                max: 10.0,
            },
            "s",
        )
        .default("0.2")
        .doc("cyber-pilot silence before failsafe"),
        ParamSpec::new("recover_frames", ParamKind::Int { min: 1, max: 1000 }, "1")
            .default("3")
            .doc("consecutive cyber-pilot frames needed to leave failsafe"),
        ParamSpec::new("latch", ParamKind::Bool, "1")
            .default("false")
            .doc("after a failsafe in autonomous mode, wait for the pilot to cycle the switch"),
        ParamSpec::new(
            "pilot_timeout",
            ParamKind::Float {
                min: 0.01,
                max: 10.0,
            },
            "s",
        )
        .default("0.5")
        .doc("pilot receiver silence before pilot failsafe"),
        ParamSpec::new(
            "throttle_mix",
            ParamKind::Str {
                choices: &["offset", "centre", "auto"],
            },
            "1",
        )
        .default("\"offset\"")
        .doc("offset: auto + (pilot - pilot at engage); centre: pilot + auto - 1500; auto"),
        ParamSpec::new(
            "min_us",
            ParamKind::Int {
                min: 800,
                max: 1499,
            },
            "us",
        )
        .default("1000")
        .doc("lowest mixed interval"),
        ParamSpec::new(
            "max_us",
            ParamKind::Int {
                min: 1501,
                max: 2200,
            },
            "us",
        )
        .default("2000")
        .doc("highest mixed interval"),
    ],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 44,
    build,
    portable: true,
};

/// How the throttle channel is mixed in autonomous mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ThrottleMix {
    /// `auto + (pilot − pilot_at_engage)`.
    Offset,
    /// `pilot + (auto − 1500)`.
    Centre,
    /// `auto`.
    Auto,
}

/// Configuration of the mixer.
#[derive(Clone, Copy, Debug)]
pub struct MixerConfig {
    pub timeout_ticks: Tick,
    pub pilot_timeout_ticks: Tick,
    pub recover_frames: u32,
    pub latch: bool,
    pub throttle_mix: ThrottleMix,
    pub min_us: u16,
    pub max_us: u16,
}

/// The hybrid mixer's state.
#[derive(Clone, Debug)]
pub struct HybridMixer {
    cfg: MixerConfig,
    pilot: Option<RcChannels>,
    pilot_tick: Tick,
    pilot_seen: Option<Tick>,
    auto: RcChannels,
    auto_tick: Option<Tick>,
    auto_seen: Option<Tick>,
    failsafe: bool,
    good_run: u32,
    latched: bool,
    engaged: bool,
    throttle_ref: u16,
    status: MixerStatus,
}

fn build(p: &Params, ctx: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let us = |name: &str| -> Result<u16, ParamError> {
        u16::try_from(p.i64(name)?).map_err(|_| ParamError::new(name, "does not fit in u16"))
    };
    let throttle_mix = match p.string("throttle_mix")?.as_str() {
        "offset" => ThrottleMix::Offset,
        "centre" => ThrottleMix::Centre,
        "auto" => ThrottleMix::Auto,
        other => {
            return Err(ParamError::new(
                "throttle_mix",
                format!("unknown `{other}`"),
            ));
        }
    };
    let recover_frames = u32::try_from(p.i64("recover_frames")?)
        .map_err(|_| ParamError::new("recover_frames", "must be positive"))?;
    Ok(Box::new(HybridMixer::new(MixerConfig {
        timeout_ticks: ctx.timeout_ticks("timeout", p.f64("timeout")?)?,
        pilot_timeout_ticks: ctx.timeout_ticks("pilot_timeout", p.f64("pilot_timeout")?)?,
        recover_frames,
        latch: p.bool("latch")?,
        throttle_mix,
        min_us: us("min_us")?,
        max_us: us("max_us")?,
    })))
}

fn plausible(rc: &RcChannels, min_count: u8) -> bool {
    rc.count >= min_count
        && rc.us[..usize::from(rc.count).min(16)]
            .iter()
            .all(|v| (PLAUSIBLE_MIN_US..=PLAUSIBLE_MAX_US).contains(v))
}

/// Flight mode from the pilot's switch channels 4 and 5 (> 1700 µs = on, [`channel`]).
pub fn decode_mode(pilot: &RcChannels) -> FlightMode {
    channel::flight_mode(pilot)
}

/// The output of one release.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixOutput {
    /// `None` until a valid pilot frame has been received.
    pub rc: Option<(RcChannels, FlightMode)>,
    pub status: MixerStatus,
}

impl HybridMixer {
    pub fn new(cfg: MixerConfig) -> Self {
        Self {
            cfg,
            pilot: None,
            pilot_tick: 0,
            pilot_seen: None,
            auto: RcChannels::default(),
            auto_tick: None,
            auto_seen: None,
            failsafe: true,
            good_run: 0,
            latched: false,
            engaged: false,
            throttle_ref: CENTRE_US,
            status: MixerStatus {
                failsafe: true,
                auto_age_ticks: u64::MAX,
                ..MixerStatus::default()
            },
        }
    }

    fn clamp(&self, v: i32) -> u16 {
        v.clamp(i32::from(self.cfg.min_us), i32::from(self.cfg.max_us)) as u16
    }

    /// One release at tick `now`, given the latest samples of `pilot` and `auto`
    /// with their publication ticks.
    pub fn mix(
        &mut self,
        pilot: Option<(&RcChannels, Tick)>,
        auto: Option<(&RcChannels, Tick)>,
        now: Tick,
    ) -> MixOutput {
        // pilot frames
        if let Some((p, t)) = pilot.filter(|(_, t)| self.pilot_seen != Some(*t)) {
            self.pilot_seen = Some(t);
            if plausible(p, 6) {
                self.pilot = Some(*p);
                self.pilot_tick = t;
                self.status.pilot_frames += 1;
            } else {
                self.status.bad_frames += 1;
            }
        }
        // cyber-pilot frames
        if let Some((a, t)) = auto.filter(|(_, t)| self.auto_seen != Some(*t)) {
            self.auto_seen = Some(t);
            if plausible(a, 4) && !a.failsafe {
                self.auto = *a;
                self.auto_tick = Some(t);
                self.status.auto_frames += 1;
                self.good_run = self.good_run.saturating_add(1);
            } else {
                self.status.bad_frames += 1;
                self.good_run = 0;
            }
        }
        let age = self.auto_tick.map_or(u64::MAX, |t| now.saturating_sub(t));
        let timed_out = age > self.cfg.timeout_ticks;
        if !self.failsafe && timed_out {
            self.failsafe = true;
            self.good_run = 0;
            self.status.failsafe_events += 1;
        } else if self.failsafe && !timed_out && self.good_run >= self.cfg.recover_frames {
            self.failsafe = false;
        }
        self.status.auto_age_ticks = age;
        self.status.failsafe = self.failsafe;

        let Some(pilot) = self.pilot else {
            self.status.auto_active = false;
            self.status.buzzer = false;
            self.status.pilot_failsafe = true;
            return MixOutput {
                rc: None,
                status: self.status,
            };
        };
        let pilot_stale = now.saturating_sub(self.pilot_tick) > self.cfg.pilot_timeout_ticks;
        let pilot_failsafe = pilot.failsafe || pilot_stale;
        let mut mode = decode_mode(&pilot);
        if pilot_failsafe {
            mode = FlightMode::default();
        }
        if self.cfg.latch {
            if self.failsafe && mode.autonomous {
                self.latched = true;
            } else if !mode.autonomous {
                self.latched = false;
            }
        }
        let active = mode.autonomous && !self.failsafe && !self.latched;
        if active && !self.engaged {
            self.throttle_ref = pilot.us[THROTTLE];
        }
        self.engaged = active;

        let mut out = pilot;
        if pilot_failsafe {
            out.failsafe = true;
        }
        if active {
            let c = i32::from(CENTRE_US);
            let p = |ch: usize| i32::from(pilot.us[ch]);
            let a = |ch: usize| i32::from(self.auto.us[ch]);
            for ch in [ROLL, PITCH, YAW] {
                out.us[ch] = self.clamp(p(ch) + a(ch) - c);
            }
            let thr = match self.cfg.throttle_mix {
                ThrottleMix::Offset => a(THROTTLE) + p(THROTTLE) - i32::from(self.throttle_ref),
                ThrottleMix::Centre => p(THROTTLE) + a(THROTTLE) - c,
                ThrottleMix::Auto => a(THROTTLE),
            };
            out.us[THROTTLE] = self.clamp(thr);
        }
        self.status.auto_active = active;
        self.status.pilot_failsafe = pilot_failsafe;
        self.status.buzzer = (self.failsafe || self.latched) && decode_mode(&pilot).autonomous;
        MixOutput {
            rc: Some((out, mode)),
            status: self.status,
        }
    }
}

impl Block for HybridMixer {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let pilot = io.read_stamped(PILOT).map(|(v, t)| (*v, t));
        let auto = io.read_stamped(AUTO).map(|(v, t)| (*v, t));
        let out = self.mix(
            pilot.as_ref().map(|(v, t)| (v, *t)),
            auto.as_ref().map(|(v, t)| (v, *t)),
            ctx.tick,
        );
        if let Some((rc, mode)) = out.rc {
            io.write(RC, rc);
            io.write(MODE, mode);
        }
        io.write(STATUS, out.status);
        io.count_to(BAD_FRAMES, out.status.bad_frames);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// 1 tick = 1 ms; timeout 100 ms, pilot timeout 500 ms.
    fn cfg(mix: ThrottleMix) -> MixerConfig {
        MixerConfig {
            timeout_ticks: 100,
            pilot_timeout_ticks: 500,
            recover_frames: 3,
            latch: false,
            throttle_mix: mix,
            min_us: 1000,
            max_us: 2000,
        }
    }

    fn rc(ch: [u16; 6]) -> RcChannels {
        let mut r = RcChannels::default();
        r.us[..6].copy_from_slice(&ch);
        r
    }

    const AUTO_ON: u16 = 2000;

    /// Feeds `n` auto frames 20 ticks apart starting at `t0`, pilot republished too.
    fn run(
        m: &mut HybridMixer,
        pilot: &RcChannels,
        auto: &RcChannels,
        t0: Tick,
        n: u64,
    ) -> MixOutput {
        let mut out = None;
        for i in 0..n {
            let t = t0 + 20 * i;
            out = Some(m.mix(Some((pilot, t)), Some((auto, t)), t));
        }
        out.unwrap()
    }

    #[test]
    fn manual_mode_passes_pilot_through() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let pilot = rc([1400, 1600, 1300, 1550, 1000, 2000]);
        let auto = rc([1800, 1200, 1700, 1500, 1000, 1000]);
        let o = run(&mut m, &pilot, &auto, 0, 5);
        let (out, mode) = o.rc.unwrap();
        assert_eq!(out, pilot);
        assert_eq!(
            mode,
            FlightMode {
                autonomous: false,
                mission: true
            }
        );
        assert!(!o.status.auto_active && !o.status.failsafe && !o.status.buzzer);
        assert_eq!(o.status.auto_frames, 5);
    }

    #[test]
    fn hybrid_sum_with_sign_and_offset_throttle() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let pilot = rc([1400, 1600, 1300, 1550, AUTO_ON, 1000]);
        let auto = rc([1800, 1200, 1700, 1450, 1000, 1000]);
        // frames 1 and 2: still in failsafe (hysteresis of 3 frames)
        let o = run(&mut m, &pilot, &auto, 0, 2);
        assert!(o.status.failsafe && o.status.buzzer && !o.status.auto_active);
        assert_eq!(o.rc.unwrap().0, pilot);
        let o = run(&mut m, &pilot, &auto, 40, 1);
        assert!(o.status.auto_active && !o.status.failsafe && !o.status.buzzer);
        let (out, _) = o.rc.unwrap();
        // 1400 + 300, 1600 - 300, throttle = auto 1700 + (1300 - 1300), 1550 - 50
        assert_eq!(&out.us[..6], &[1700, 1300, 1700, 1500, AUTO_ON, 1000]);
        // pilot raises the throttle stick by 100 µs and pushes roll to 1900: clamped
        let pilot2 = rc([1900, 1600, 1400, 1550, AUTO_ON, 1000]);
        let o = run(&mut m, &pilot2, &auto, 60, 1);
        assert_eq!(&o.rc.unwrap().0.us[..4], &[2000, 1300, 1800, 1500]);
    }

    #[test]
    fn centre_and_auto_throttle_rules() {
        let pilot = rc([1500, 1500, 1300, 1500, AUTO_ON, 1000]);
        let auto = rc([1500, 1500, 1600, 1500, 1000, 1000]);
        let mut m = HybridMixer::new(cfg(ThrottleMix::Centre));
        let o = run(&mut m, &pilot, &auto, 0, 3);
        assert_eq!(o.rc.unwrap().0.us[THROTTLE], 1400);
        let mut m = HybridMixer::new(cfg(ThrottleMix::Auto));
        let o = run(&mut m, &pilot, &auto, 0, 3);
        assert_eq!(o.rc.unwrap().0.us[THROTTLE], 1600);
    }

    #[test]
    fn timeout_hands_back_to_pilot_with_buzzer_and_recovers() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let pilot = rc([1500, 1500, 1300, 1500, AUTO_ON, 1000]);
        let auto = rc([1600, 1500, 1500, 1500, 1000, 1000]);
        let o = run(&mut m, &pilot, &auto, 0, 4); // last frame at t = 60
        assert!(o.status.auto_active);
        assert_eq!(o.rc.unwrap().0.us[ROLL], 1600);
        // the cyber-pilot stops: the same sample (tick 60) stays on the wire
        let o = m.mix(Some((&pilot, 160)), Some((&auto, 60)), 160);
        assert!(
            o.status.auto_active,
            "age 100 ticks == timeout: still alive"
        );
        let o = m.mix(Some((&pilot, 161)), Some((&auto, 60)), 161);
        assert!(o.status.failsafe && o.status.buzzer && !o.status.auto_active);
        assert_eq!(o.status.failsafe_events, 1);
        assert_eq!(o.status.auto_age_ticks, 101);
        assert_eq!(o.rc.unwrap().0, pilot);
        // frames come back: 2 are not enough, the 3rd re-engages
        let o = run(&mut m, &pilot, &auto, 200, 2);
        assert!(o.status.failsafe);
        let o = run(&mut m, &pilot, &auto, 240, 1);
        assert!(o.status.auto_active && !o.status.buzzer);
        assert_eq!(o.status.failsafe_events, 1);
    }

    #[test]
    fn failsafe_in_manual_mode_has_no_buzzer() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let pilot = rc([1500, 1500, 1300, 1500, 1000, 1000]);
        let o = m.mix(Some((&pilot, 0)), None, 0);
        assert!(o.status.failsafe && !o.status.buzzer);
        assert_eq!(o.status.auto_age_ticks, u64::MAX);
        assert_eq!(o.rc.unwrap().0, pilot);
    }

    #[test]
    fn latch_waits_for_switch_cycle() {
        let mut c = cfg(ThrottleMix::Offset);
        c.latch = true;
        let mut m = HybridMixer::new(c);
        let on = rc([1500, 1500, 1300, 1500, AUTO_ON, 1000]);
        let off = rc([1500, 1500, 1300, 1500, 1000, 1000]);
        let auto = rc([1600, 1500, 1500, 1500, 1000, 1000]);
        // engaging before the cyber-pilot runs latches too: start with the switch off
        let o = run(&mut m, &off, &auto, 0, 3);
        assert!(!o.status.failsafe);
        let o = run(&mut m, &on, &auto, 60, 1);
        assert!(o.status.auto_active);
        let o = m.mix(Some((&on, 300)), Some((&auto, 60)), 300);
        assert!(o.status.failsafe && o.status.buzzer);
        let o = run(&mut m, &on, &auto, 400, 5);
        assert!(!o.status.failsafe && !o.status.auto_active && o.status.buzzer);
        let o = run(&mut m, &off, &auto, 500, 1);
        assert!(!o.status.auto_active && !o.status.buzzer);
        let o = run(&mut m, &on, &auto, 520, 1);
        assert!(o.status.auto_active);
    }

    #[test]
    fn pilot_failsafe_forces_manual_and_flags_output() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let auto = rc([1600, 1500, 1500, 1500, 1000, 1000]);
        let mut pilot = rc([1500, 1500, 1300, 1500, AUTO_ON, AUTO_ON]);
        let o = run(&mut m, &pilot, &auto, 0, 3);
        assert!(o.status.auto_active);
        pilot.failsafe = true;
        let o = run(&mut m, &pilot, &auto, 60, 1);
        let (out, mode) = o.rc.unwrap();
        assert_eq!(mode, FlightMode::default());
        assert!(out.failsafe && o.status.pilot_failsafe && !o.status.auto_active);
        assert_eq!(out.us[ROLL], 1500);
        // stale pilot frames (no new publication for > 500 ticks) -> failsafe too
        pilot.failsafe = false;
        let _ = run(&mut m, &pilot, &auto, 80, 1);
        let o = m.mix(Some((&pilot, 80)), Some((&auto, 581)), 581);
        assert!(o.status.pilot_failsafe && o.rc.unwrap().0.failsafe);
    }

    #[test]
    fn no_pilot_publishes_nothing_and_bad_frames_are_counted() {
        let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
        let bad = rc([1500, 1500, 5000, 1500, 1000, 1000]);
        let o = m.mix(Some((&bad, 0)), Some((&bad, 0)), 0);
        assert!(o.rc.is_none());
        assert_eq!(o.status.bad_frames, 2);
        // the same sample read again is not a new frame
        let o = m.mix(Some((&bad, 0)), Some((&bad, 0)), 10);
        assert_eq!(o.status.bad_frames, 2);
        let few = RcChannels {
            count: 3,
            ..RcChannels::default()
        };
        let o = m.mix(None, Some((&few, 20)), 20);
        assert_eq!(o.status.bad_frames, 3);
        assert_eq!(o.status.auto_frames, 0);
    }

    mod chain {
        //! The whole RC path through the lockstep executor: cyber-pilot -> rc_encoding
        //! -> link_encode -> link_decode -> hybrid_mixer.auto; pilot -> sbus_encode ->
        //! sbus_decode -> hybrid_mixer.pilot; hybrid_mixer.rc -> ppm_encode -> ppm_decode.
        use dart_framework::block::BuildContext;
        use dart_framework::graph::{GraphBlock, GraphWire, Loc};
        use dart_framework::msg::{AttitudeCommand, MixerStatus, RcChannels};
        use dart_framework::param::ParamError;
        use dart_framework::{
            Block, BlockSpec, Context, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Registry,
        };
        use dart_framework::{Graph, TimeBase};

        const CMD: Out<AttitudeCommand> = Out::new(0, "command", "");
        const PILOT_RC: Out<RcChannels> = Out::new(0, "rc", "");

        struct CmdSrc(u64);
        impl Block for CmdSrc {
            fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
                if ctx.k < self.0 {
                    io.write(
                        CMD,
                        AttitudeCommand {
                            roll: 6f64.to_radians(),
                            pitch: 0.0,
                            yaw_rate: 0.0,
                            thrust: 0.5,
                        },
                    );
                }
            }
        }
        fn build_cmd(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
            Ok(Box::new(CmdSrc(p.i64("stop_after")? as u64)))
        }
        const CMD_SRC: BlockSpec = BlockSpec {
            kind: "test_cmd_src",
            doc: "test",
            inputs: &[],
            outputs: &[CMD.spec()],
            params: &[ParamSpec::new(
                "stop_after",
                ParamKind::Int {
                    min: 0,
                    max: 100000,
                },
                "1",
            )],
            rates: RateSpec::Range { min: 1, max: 1000 },
            default_rate: 22,
            build: build_cmd,
            portable: true,
        };

        struct PilotSrc;
        impl Block for PilotSrc {
            fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
                let mut rc = RcChannels::default();
                rc.us[..6].copy_from_slice(&[1450, 1500, 1400, 1500, 2000, 1000]);
                io.write(PILOT_RC, rc);
            }
        }
        fn build_pilot(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
            Ok(Box::new(PilotSrc))
        }
        const PILOT_SRC: BlockSpec = BlockSpec {
            kind: "test_pilot_src",
            doc: "test",
            inputs: &[],
            outputs: &[PILOT_RC.spec()],
            params: &[],
            rates: RateSpec::Range { min: 1, max: 1000 },
            default_rate: 44,
            build: build_pilot,
            portable: true,
        };

        /// (name, kind, rate, params) of one block of the chain.
        type BlockRow = (
            &'static str,
            &'static str,
            u32,
            &'static [(&'static str, &'static str)],
        );
        const BLOCKS: &[BlockRow] = &[
            ("cyber", "test_cmd_src", 22, &[("stop_after", "22")]),
            ("enc", "rc_encoding", 44, &[]),
            ("down", "link_encode", 44, &[]),
            ("up", "link_decode", 44, &[]),
            ("pilot", "test_pilot_src", 44, &[]),
            ("sbus_tx", "sbus_encode", 100, &[]),
            ("sbus_rx", "sbus_decode", 100, &[]),
            ("mixer", "hybrid_mixer", 44, &[("timeout", "0.2")]),
            ("ppm_tx", "ppm_encode", 44, &[]),
            ("ppm_rx", "ppm_decode", 44, &[]),
        ];
        const WIRES: &[(&str, &str, &str, &str)] = &[
            ("cyber", "command", "enc", "command"),
            ("enc", "rc", "down", "setpoints"),
            ("down", "frame", "up", "frame"),
            ("up", "setpoints", "mixer", "auto"),
            ("pilot", "rc", "sbus_tx", "rc"),
            ("sbus_tx", "frame", "sbus_rx", "frame"),
            ("sbus_rx", "rc", "mixer", "pilot"),
            ("mixer", "rc", "ppm_tx", "rc"),
            ("ppm_tx", "frame", "ppm_rx", "frame"),
        ];

        /// Builds the checked graph directly (the RON loader is not needed for this).
        fn graph() -> Graph {
            let reg = Registry::build(&[&crate::all(), &[CMD_SRC, PILOT_SRC]]).unwrap();
            let time = TimeBase::from_rates(BLOCKS.iter().map(|b| b.2)).unwrap();
            let blocks: Vec<GraphBlock> = BLOCKS
                .iter()
                .map(|(name, kind, rate, params)| {
                    let spec = *reg.get(kind).unwrap();
                    GraphBlock {
                        name: name.to_string(),
                        kind: kind.to_string(),
                        spec,
                        rate_hz: *rate,
                        deadline_ticks: time.period_ticks(*rate),
                        params: Params::resolve(spec.params, params).unwrap(),
                        process: None,
                        wcet_s: None,
                        loc: Loc::command_line(),
                        driver: None,
                    }
                })
                .collect();
            let idx = |n: &str| blocks.iter().position(|b| b.name == n).unwrap();
            let wires = WIRES
                .iter()
                .map(|(fb, fp, tb, tp)| GraphWire {
                    from: idx(fb),
                    from_port: blocks[idx(fb)].spec.output(fp).unwrap().0,
                    to: idx(tb),
                    to_port: blocks[idx(tb)].spec.input(tp).unwrap().0,
                })
                .collect();
            Graph {
                blocks,
                wires,
                time,
                text: String::new(),
                recorder: None,
            }
        }

        #[test]
        fn end_to_end_through_the_executor() {
            let graph = graph();
            let base = graph.time.base_hz;
            let mut rt = dart_framework::exec::Runtime::new(graph, 1).unwrap();
            let status = rt.channel("mixer.status").unwrap();
            let fc = rt.channel("ppm_rx.rc").unwrap();
            // 0.9 s: the cyber-pilot (6 deg roll = +100 µs, thrust 0.5) is mixed in
            rt.run_until(base * 9 / 10, &mut ());
            let (s, _) = rt.read::<MixerStatus>(status).unwrap();
            assert!(s.auto_active && !s.failsafe && !s.buzzer, "{s:?}");
            let (rc, _) = rt.read::<RcChannels>(fc).unwrap();
            // roll 1450 + 100; throttle offset rule: 1500 + (1400 - 1400)
            assert_eq!(&rc.us[..6], &[1550, 1500, 1500, 1500, 2000, 1000]);
            // the cyber-pilot stops after 1 s: pilot passed through, buzzer on
            rt.run_until(base * 2, &mut ());
            let (s, _) = rt.read::<MixerStatus>(status).unwrap();
            assert!(s.failsafe && s.buzzer && !s.auto_active, "{s:?}");
            assert_eq!(s.failsafe_events, 1);
            let (rc, _) = rt.read::<RcChannels>(fc).unwrap();
            assert_eq!(&rc.us[..6], &[1450, 1500, 1400, 1500, 2000, 1000]);
        }
    }

    proptest! {
        #[test]
        fn output_always_clamped(
            p in proptest::array::uniform6(700u16..=2300),
            a in proptest::array::uniform6(700u16..=2300),
        ) {
            let mut pilot = rc(p);
            pilot.us[channel::AUTONOMOUS] = AUTO_ON;
            let mut m = HybridMixer::new(cfg(ThrottleMix::Offset));
            let o = run(&mut m, &pilot, &rc(a), 0, 4);
            prop_assert!(o.status.auto_active);
            let (out, _) = o.rc.unwrap();
            for ch in 0..4 {
                prop_assert!((1000..=2000).contains(&out.us[ch]));
            }
            // roll: exact signed sum when inside the range
            let s = i32::from(p[0]) + i32::from(a[0]) - 1500;
            prop_assert_eq!(i32::from(out.us[0]), s.clamp(1000, 2000));
        }
    }
}
