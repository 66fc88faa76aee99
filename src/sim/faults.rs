//! `dart sim --fault KIND@T[+DURATION]` (docs/faults.md): the fault windows of the
//! simulated devices written into the graph before it is built, and the observer that
//! reports, per fault, when the stack detected it, what it did, the largest deviation
//! from the set-point and the outcome (`--json`: `faults`).
//!
//! A fault becomes the `faults` parameter of the one block of its device kind
//! (`dart_sim::fault`); the link faults insert `link_encode → link_fault →
//! link_decode` on the wire into the hybrid mixer's `auto` input (the mixer link of
//! 3.2.4, which the simulated graphs carry in memory). The faulted graph is an
//! ordinary graph: it is what `--record` stores, so a faulted run replays bit for bit.

use dart::Error;
use dart_framework::Tick;
use dart_framework::exec::Observer;
use dart_framework::graph::{Graph, MemSource, Override};
use dart_framework::msg::{AnySlot, BodyState, FlightMode, Health, MixerStatus, Setpoint, Slot};
use std::str::FromStr;

/// One `--fault` of the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultArg {
    pub kind: &'static FaultKind,
    pub at: f64,
    /// Seconds; `None`: to the end of the run.
    pub duration: Option<f64>,
}

/// A fault kind of the command line: the device block it goes to and its name there.
#[derive(Debug, PartialEq)]
pub struct FaultKind {
    pub name: &'static str,
    /// Kind of the block that carries it (`link` for the inserted wire).
    pub block_kind: &'static str,
    pub fault: &'static str,
    /// The defined safe behaviour (docs/faults.md).
    pub expected: &'static str,
}

const LINK: &str = "link_fault";

pub const KINDS: &[FaultKind] = &[
    FaultKind {
        name: "imu-nan",
        block_kind: "imu_sensor",
        fault: "nan",
        expected: "NaN samples rejected and counted, attitude and estimate carried on",
    },
    FaultKind {
        name: "imu-freeze",
        block_kind: "imu_sensor",
        fault: "freeze",
        expected: "the frozen samples are plausible: the estimate drifts, the markers correct it",
    },
    FaultKind {
        name: "imu-bias",
        block_kind: "imu_sensor",
        fault: "gyro_bias",
        expected: "gyro bias step absorbed by the attitude filter",
    },
    FaultKind {
        name: "imu-accel-bias",
        block_kind: "imu_sensor",
        fault: "accel_bias",
        expected: "accelerometer bias step absorbed by the estimator",
    },
    FaultKind {
        name: "camera-stall",
        block_kind: "marker_camera",
        fault: "stall",
        expected: "no fresh pose: hold (level, bounded hover trim), resume with the frames",
    },
    FaultKind {
        name: "occlusion",
        block_kind: "marker_camera",
        fault: "occlusion",
        expected: "marker lost: hold (level, bounded hover trim), resume when seen again",
    },
    FaultKind {
        name: "flips",
        block_kind: "marker_camera",
        fault: "flips",
        expected: "ambiguity flips rejected or filtered; mission continues",
    },
    FaultKind {
        name: "t265-jump",
        block_kind: "t265",
        fault: "jump",
        expected: "position jump followed like a set-point step (no detection possible)",
    },
    FaultKind {
        name: "t265-lost",
        block_kind: "t265",
        fault: "lost",
        expected: "pose invalid: hold (level, bounded hover trim), resume with tracking",
    },
    FaultKind {
        name: "link-loss",
        block_kind: LINK,
        fault: "loss",
        expected: "mixer failsafe after its timeout: pilot's sticks passed through, buzzer on",
    },
    FaultKind {
        name: "link-corrupt",
        block_kind: LINK,
        fault: "corrupt",
        expected: "corrupted frames rejected by the CRC; no frame for the timeout: mixer failsafe, buzzer",
    },
    FaultKind {
        name: "rx-failsafe",
        block_kind: "pilot",
        fault: "rx_failsafe",
        expected: "pilot failsafe: manual mode, FC failsafe (level, failsafe throttle / landing)",
    },
    FaultKind {
        name: "takeover",
        block_kind: "pilot",
        fault: "takeover",
        expected: "autonomy off: the pilot flies; the cyber-pilot resumes when switched on again",
    },
];

fn kind_names() -> String {
    KINDS.iter().map(|k| k.name).collect::<Vec<_>>().join(", ")
}

impl FromStr for FaultArg {
    type Err = String;

    /// `KIND@T[+DURATION]`, seconds of logical time.
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, time) = s
            .split_once('@')
            .ok_or_else(|| format!("`{s}`: expected KIND@T[+DURATION], kinds: {}", kind_names()))?;
        let kind = KINDS
            .iter()
            .find(|k| k.name == name)
            .ok_or_else(|| format!("unknown fault kind `{name}` (known: {})", kind_names()))?;
        let (at, duration) = match time.split_once('+') {
            Some((a, d)) => (a, Some(d)),
            None => (time, None),
        };
        let secs = |what: &str, v: &str| -> Result<f64, String> {
            match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() && (0.0..=1e6).contains(&x) => Ok(x),
                _ => Err(format!(
                    "`{s}`: {what} `{v}` must be a number of seconds in [0, 1e6]"
                )),
            }
        };
        let at = secs("onset", at)?;
        let duration = duration.map(|d| secs("duration", d)).transpose()?;
        if duration == Some(0.0) {
            return Err(format!("`{s}`: a duration of 0 s is no fault"));
        }
        Ok(Self { kind, at, duration })
    }
}

impl FaultArg {
    fn ron(&self) -> String {
        format!(
            "(kind: {:?}, at: {:?}, duration: {:?})",
            self.kind.fault,
            self.at,
            self.duration.unwrap_or(-1.0)
        )
    }

    fn end(&self) -> f64 {
        self.duration.map_or(f64::INFINITY, |d| self.at + d)
    }
}

/// Name of the one block of `kind` in `graph`.
fn block_of(graph: &Graph, kind: &str, fault: &str) -> Result<String, Error> {
    let found: Vec<&str> = graph
        .blocks
        .iter()
        .filter(|b| b.kind == kind)
        .map(|b| b.name.as_str())
        .collect();
    match found.as_slice() {
        [one] => Ok(one.to_string()),
        [] => Err(Error::Input(format!(
            "--fault {fault}: the graph has no `{kind}` block to carry it"
        ))),
        many => Err(Error::Input(format!(
            "--fault {fault}: the graph has several `{kind}` blocks ({}); give the fault \
             with --param BLOCK.faults=[...] (docs/faults.md)",
            many.join(", ")
        ))),
    }
}

/// Names of the blocks the link faults insert.
pub const LINK_TX: &str = "fault_link_tx";
pub const LINK_WIRE: &str = "fault_link";
pub const LINK_RX: &str = "fault_link_rx";

/// The graph with the faults of `faults` written in (their `faults` parameters, the
/// link inserted). `user` are the command line's `--param`s: a block given its
/// `faults` by both is an error.
pub fn apply(graph: Graph, faults: &[FaultArg], user: &[Override]) -> Result<Graph, Error> {
    if faults.is_empty() {
        return Ok(graph);
    }
    let mut text = graph.text.clone();
    let mut per_block: Vec<(String, Vec<String>)> = Vec::new();
    let mut link = false;
    for f in faults {
        let block = if f.kind.block_kind == LINK {
            link = true;
            LINK_WIRE.to_string()
        } else {
            block_of(&graph, f.kind.block_kind, f.kind.name)?
        };
        if user.iter().any(|o| o.block == block && o.param == "faults") {
            return Err(Error::Input(format!(
                "--fault {} and --param {block}.faults both set the faults of `{block}`; \
                 give them all in one of the two",
                f.kind.name
            )));
        }
        match per_block.iter_mut().find(|(b, _)| *b == block) {
            Some((_, list)) => list.push(f.ron()),
            None => per_block.push((block, vec![f.ron()])),
        }
    }
    if link {
        text = insert_link(&graph, &text)?;
    }
    let overrides = per_block
        .into_iter()
        .map(|(b, list)| {
            format!("{b}.faults=[{}]", list.join(", "))
                .parse::<Override>()
                .map_err(Error::input)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let src = MemSource {
        files: vec![("faulted.ron".to_string(), text)],
    };
    Ok(dart_framework::graph::load_runnable(
        &src,
        "faulted.ron",
        &dart::load::registry()?,
        &overrides,
    )?)
}

/// The expanded graph `text` with `link_encode → link_fault → link_decode` in the wire
/// that feeds the hybrid mixer's `auto` input.
fn insert_link(graph: &Graph, text: &str) -> Result<String, Error> {
    let mixer = block_of(graph, "hybrid_mixer", "link-loss/link-corrupt")?;
    let m = graph
        .block(&mixer)
        .ok_or_else(|| Error::Run(format!("block `{mixer}` vanished")))?;
    let auto = graph.blocks[m]
        .spec
        .inputs
        .iter()
        .position(|p| p.name == "auto");
    let wire = graph
        .wires
        .iter()
        .find(|w| w.to == m && Some(w.to_port) == auto)
        .ok_or_else(|| {
            Error::Input(format!(
                "--fault link-*: nothing is wired into `{mixer}.auto`, so there is no mixer link"
            ))
        })?;
    let from = graph.output_name(wire.from, wire.from_port);
    let line = format!("        \"{from} -> {mixer}.auto\",\n");
    let blocks_end = "    },\n    wires: [\n";
    if !text.contains(&line) || !text.contains(blocks_end) {
        return Err(Error::Run(format!(
            "--fault link-*: the expanded graph does not have the layout of `dart graph \
             expand` (wire `{from} -> {mixer}.auto`)"
        )));
    }
    let proc = |b: usize| graph.process(b).to_string();
    let (p_tx, p_rx) = (proc(wire.from), proc(m));
    let blocks = format!(
        "        {LINK_TX:?}: (kind: \"link_encode\", rate: 1000, process: {p_tx:?}),\n\
         \x20       {LINK_WIRE:?}: (kind: \"link_fault\", rate: 1000, process: {p_rx:?}),\n\
         \x20       {LINK_RX:?}: (kind: \"link_decode\", rate: 1000, process: {p_rx:?}),\n"
    );
    let wires = format!(
        "        \"{from} -> {LINK_TX}.setpoints\",\n\
         \x20       \"{LINK_TX}.frame -> {LINK_WIRE}.input\",\n\
         \x20       \"{LINK_WIRE}.output -> {LINK_RX}.frame\",\n\
         \x20       \"{LINK_RX}.setpoints -> {mixer}.auto\",\n"
    );
    let text = text.replacen(&line, &wires, 1);
    Ok(text.replacen(blocks_end, &format!("{blocks}{blocks_end}"), 1))
}

/// What the stack did about one fault (`--json`: `faults`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct FaultReport {
    pub kind: String,
    pub at_s: f64,
    /// `None`: to the end of the run.
    pub duration_s: Option<f64>,
    /// The defined safe behaviour (docs/faults.md).
    pub expected: String,
    /// First sign in the stack at or after the onset: a health counter of a flight
    /// block growing, the mixer's failsafe flags, the flight mode.
    pub detected_at_s: Option<f64>,
    /// What first showed the fault (`block.counter`, `mixer failsafe`, ...).
    pub detected_by: Option<String>,
    /// Safe behaviours seen from the onset to 2 s after the window: `hold`,
    /// `mixer failsafe (pilot, buzzer)`, `pilot failsafe (manual)`, `manual`,
    /// `rejected` (a counter grew and the stack flew on).
    pub actions: Vec<String>,
    /// Largest distance between the truth and the set-point from the onset to 2 s
    /// after the window, cm.
    pub max_deviation_cm: f64,
    /// The drone touched the ground after the onset.
    pub ground_contact: bool,
    /// When it first did, and its speed just before (a landing or a fall).
    pub ground_contact_at_s: Option<f64>,
    pub touchdown_speed_m_s: Option<f64>,
}

/// Channels the watch reads.
pub struct WatchChannels {
    pub truth: usize,
    pub setpoint: usize,
    /// (channel, block name, counter names) of each flight block's health output.
    pub health: Vec<(usize, String, Vec<&'static str>)>,
    /// (channel, block name) of the hold counter (`control_routine.health`, counter 0).
    pub hold: Option<usize>,
    pub mixer_status: Option<usize>,
    pub mode: Option<usize>,
}

impl WatchChannels {
    pub fn new(rt: &dart_framework::exec::Runtime, truth: usize, setpoint: usize) -> Self {
        let g = &rt.graph;
        let sim: Vec<&str> = dart_sim::all().iter().map(|s| s.kind).collect();
        let mut health = Vec::new();
        let mut hold = None;
        let (mut mixer_status, mut mode) = (None, None);
        for b in &g.blocks {
            if sim.contains(&b.kind.as_str()) {
                continue;
            }
            if let Some(h) = b.spec.health()
                && let Some(ch) = rt.channel(&format!("{}.{}", b.name, h.name))
            {
                if b.kind == "control_routine" {
                    hold = Some(ch);
                }
                health.push((
                    ch,
                    b.name.clone(),
                    h.counters.iter().map(|c| c.name).collect(),
                ));
            }
            if b.kind == "hybrid_mixer" {
                mixer_status = rt.channel(&format!("{}.status", b.name));
                mode = rt.channel(&format!("{}.mode", b.name));
            }
        }
        Self {
            truth,
            setpoint,
            health,
            hold,
            mixer_status,
            mode,
        }
    }
}

struct Open {
    report: FaultReport,
    from: f64,
    to: f64,
}

/// Watches a faulted run.
pub struct FaultWatch {
    ch: WatchChannels,
    base_hz: u64,
    faults: Vec<Open>,
    health: Vec<Health>,
    truth: Option<BodyState>,
    setpoint: Option<Setpoint>,
    mixer: MixerStatus,
    autonomous: Option<bool>,
}

/// Seconds after a window in which its consequences are still counted.
const AFTER: f64 = 2.0;

impl FaultWatch {
    pub fn new(ch: WatchChannels, base_hz: u64, faults: &[FaultArg]) -> Self {
        let n = ch.health.len();
        Self {
            ch,
            base_hz,
            faults: faults
                .iter()
                .map(|f| Open {
                    report: FaultReport {
                        kind: f.kind.name.to_string(),
                        at_s: f.at,
                        duration_s: f.duration,
                        expected: f.kind.expected.to_string(),
                        detected_at_s: None,
                        detected_by: None,
                        actions: Vec::new(),
                        max_deviation_cm: 0.0,
                        ground_contact: false,
                        ground_contact_at_s: None,
                        touchdown_speed_m_s: None,
                    },
                    from: f.at,
                    to: f.end() + AFTER,
                })
                .collect(),
            health: vec![Health::default(); n],
            truth: None,
            setpoint: None,
            mixer: MixerStatus::default(),
            autonomous: None,
        }
    }

    pub fn reports(&self) -> Vec<FaultReport> {
        self.faults.iter().map(|f| f.report.clone()).collect()
    }

    /// Records `sign` (and the action it means) for every fault open at `t`.
    fn seen(&mut self, t: f64, sign: &str, action: Option<&str>) {
        for f in &mut self.faults {
            if t < f.from || t > f.to {
                continue;
            }
            let r = &mut f.report;
            if r.detected_at_s.is_none() {
                r.detected_at_s = Some(t);
                r.detected_by = Some(sign.to_string());
            }
            if let Some(a) = action
                && !r.actions.iter().any(|x| x == a)
            {
                r.actions.push(a.to_string());
            }
        }
    }
}

impl Observer for FaultWatch {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let t = tick as f64 / self.base_hz as f64;
        let any = slot.as_any();
        if ch == self.ch.truth
            && let Some(s) = any.downcast_ref::<Slot<BodyState>>()
        {
            let s = s.value;
            let dev = self
                .setpoint
                .map(|sp| (s.p_fixed - sp.p_fixed).norm() * 100.0);
            for f in &mut self.faults {
                if t >= f.from
                    && t <= f.to
                    && let Some(d) = dev
                    && d.is_finite()
                {
                    f.report.max_deviation_cm = f.report.max_deviation_cm.max(d);
                }
                if t >= f.from
                    && s.on_ground
                    && !f.report.ground_contact
                    && let Some(p) = self.truth.filter(|p| !p.on_ground)
                {
                    f.report.ground_contact = true;
                    f.report.ground_contact_at_s = Some(t);
                    f.report.touchdown_speed_m_s = Some(p.v_fixed.norm());
                }
            }
            self.truth = Some(s);
        }
        if ch == self.ch.setpoint
            && let Some(s) = any.downcast_ref::<Slot<Setpoint>>()
        {
            self.setpoint = Some(s.value);
        }
        if let Some(i) = self.ch.health.iter().position(|(c, _, _)| *c == ch)
            && let Some(h) = any.downcast_ref::<Slot<Health>>()
        {
            let h = h.value;
            let grown: Vec<usize> = (0..h.counts.len())
                .filter(|k| h.counts[*k] > self.health[i].counts[*k])
                .collect();
            self.health[i] = h;
            for k in grown {
                let (_, block, names) = &self.ch.health[i];
                let counter = names.get(k).copied().unwrap_or("counter");
                let action = if Some(ch) == self.ch.hold && k == 0 {
                    "hold"
                } else {
                    "rejected"
                };
                let sign = format!("{block}.{counter}");
                self.seen(t, &sign, Some(action));
            }
        }
        if Some(ch) == self.ch.mixer_status
            && let Some(s) = any.downcast_ref::<Slot<MixerStatus>>()
        {
            let s = s.value;
            if s.failsafe && s.buzzer && !(self.mixer.failsafe && self.mixer.buzzer) {
                self.seen(t, "mixer failsafe", Some("mixer failsafe (pilot, buzzer)"));
            }
            if s.pilot_failsafe && !self.mixer.pilot_failsafe {
                self.seen(t, "pilot failsafe", Some("pilot failsafe (manual)"));
            }
            self.mixer = s;
        }
        if Some(ch) == self.ch.mode
            && let Some(m) = any.downcast_ref::<Slot<FlightMode>>()
        {
            let auto = m.value.autonomous;
            if self.autonomous == Some(true) && !auto {
                self.seen(t, "flight mode manual", Some("manual"));
            }
            self.autonomous = Some(auto);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_arguments_parse_or_say_why_not() {
        let f: FaultArg = "imu-nan@12.5+0.5".parse().unwrap();
        assert_eq!((f.kind.fault, f.at, f.duration), ("nan", 12.5, Some(0.5)));
        assert_eq!(f.ron(), "(kind: \"nan\", at: 12.5, duration: 0.5)");
        let f: FaultArg = "link-loss@20".parse().unwrap();
        assert_eq!((f.kind.block_kind, f.duration), (LINK, None));
        assert_eq!(f.ron(), "(kind: \"loss\", at: 20.0, duration: -1.0)");
        let e = "gremlin@3".parse::<FaultArg>().unwrap_err();
        assert!(
            e.contains("`gremlin`") && e.contains("imu-nan") && e.contains("takeover"),
            "{e}"
        );
        for bad in [
            "imu-nan",
            "imu-nan@",
            "imu-nan@-1",
            "imu-nan@nan",
            "imu-nan@1+0",
            "imu-nan@1+x",
        ] {
            assert!(bad.parse::<FaultArg>().is_err(), "{bad}");
        }
    }
}
