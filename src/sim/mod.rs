//! `dart sim`: fly a DART variant in the built-in simulator (lockstep, seeded, bit-exact)
//! and print the thesis-style table of tracking errors.

pub mod compare;
pub mod faults;
pub mod metrics;
pub mod monte_carlo;
pub mod report;

use clap::{Args, ValueEnum};
use dart::load::{duration_ticks, load_runnable, positive_seconds};
use dart::output::create_log;
use dart::{Error, Exit, display};
use dart_framework::Tick;
use dart_framework::exec::{Fanout, Observer, RunEnd, Runtime};
use dart_framework::graph::Override;
use dart_framework::msg::{AnySlot, MissionStatus, Slot};
use metrics::{Channels, Figures, Tracker};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Scenario {
    /// Chapter 4 (4.6): hover 4 m from the marker, straight line with a triangular
    /// velocity profile towards it, hover again at 1.5 m.
    Line,
    /// Chapter 5 (5.2, 5.8): three gates of unknown pose crossed in a given order.
    Gates,
    /// Chapter 4 (4.6.1-4.6.2, Fig. 4.13-4.15): autonomous hover 4 m in front of the
    /// marker (the line graph's start point; the line never starts) for 70 s of
    /// statistics after --settle, Fig. 4.13's acquisition interval.
    Hover,
}

/// Seconds of statistics of `--scenario hover` (Fig. 4.13: [0, 70] s).
pub const HOVER_SECONDS: f64 = 70.0;

/// How the simulated camera reaches the stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Vision {
    /// `marker_camera` detections with the noise model fitted to rendered frames (fast).
    Modelled,
    /// Rendered 660x660 frames through the real detector: `camera_render` →
    /// `marker_detector` (AprilTag 3 + IPPE), the graph's `_rendered` variant.
    Rendered,
}

/// The graph to fly: `name`, or its `_rendered` variant with rendered vision.
fn vision_graph(name: &str, vision: Vision) -> String {
    match vision {
        Vision::Modelled => name.to_string(),
        Vision::Rendered if name.ends_with("_rendered.ron") || name.ends_with("_rendered") => {
            name.to_string()
        }
        Vision::Rendered => {
            let stem = name.strip_suffix(".ron").unwrap_or(name);
            format!("{stem}_rendered.ron")
        }
    }
}

struct ScenarioDefaults {
    graph: &'static str,
    estimate: &'static str,
    setpoint: &'static str,
    status: &'static str,
    /// The block that flies the mission (its name in the graph) and its speed parameter.
    mission_block: &'static str,
    speed_param: &'static str,
    speed: f64,
}

impl Scenario {
    fn name(self) -> &'static str {
        match self {
            Self::Line => "line",
            Self::Gates => "gates",
            Self::Hover => "hover",
        }
    }

    fn defaults(self) -> ScenarioDefaults {
        match self {
            Self::Line => ScenarioDefaults {
                graph: "dart12_scf_mf_3dof.ron",
                estimate: "estimator.pose",
                setpoint: "trajectory.setpoint",
                status: "trajectory.status",
                mission_block: "trajectory",
                speed_param: "trajectory.max_speed",
                speed: 0.1,
            },
            // the line graph, held at its start point: `trajectory.start_time` after the end
            Self::Hover => ScenarioDefaults {
                speed: 0.0,
                ..Self::Line.defaults()
            },
            Self::Gates => ScenarioDefaults {
                graph: "dart2_gates.ron",
                estimate: "t265.pose",
                setpoint: "planner.setpoint",
                status: "planner.status",
                mission_block: "planner",
                speed_param: "planner.speed",
                speed: 0.8,
            },
        }
    }
}

#[derive(Args, Clone)]
pub struct SimArgs {
    /// Graph file or built-in graph name (default: the scenario's DART variant).
    pub graph: Option<String>,
    /// Mission to fly (default: the graph's: a graph with a `planner` block flies the
    /// gates, one with a `trajectory` block the line; without GRAPH, the gates).
    #[arg(long, value_enum)]
    pub scenario: Option<Scenario>,
    /// Vision in the loop: modelled detections, or rendered frames through the real
    /// detector (the graph's `_rendered.ron` variant; built in for the default graphs of
    /// both scenarios).
    #[arg(long, value_enum, default_value = "modelled")]
    pub vision: Vision,
    /// Cruise speed in m/s (gates: 0.8 or 0.1 in the thesis; line: peak speed, 0.1).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Seed of every random generator (sensor noise, dropouts).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Disturbances: `ideal` (still air, perfect motors and batteries, the default),
    /// `thesis` (the wind, battery, rotor spread, vibration and real-image vision noise
    /// of the thesis's flights: graphs/files/realism/thesis_ch4.ron for the line,
    /// realism/thesis_ch5.ron for the gates), or a profile FILE.ron of your own
    /// (docs/simulator.md, "Weather and realism").
    #[arg(long, default_value = "ideal", value_name = "ideal|thesis|FILE.ron")]
    pub realism: String,
    /// Maximum logical duration in seconds; the run ends earlier when the mission
    /// completes [default: 600; --scenario hover: --settle + 70].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Record every wire to this MCAP log (replay it with `dart replay`).
    #[arg(long, value_name = "LOG")]
    pub record: Option<String>,
    /// Write the processed video with the telemetry overlay of the thesis (Fig. 5.8:
    /// gate and endpoints, position, error vector, attitude, flight mode, markers) as an
    /// MJPG AVI; one frame per camera image, or per marker detection (on black) when the
    /// graph renders no images. `--rec` is the thesis's name of this flag (not to be
    /// confused with `--record`, the log).
    #[arg(long, visible_alias = "rec", value_name = "FILE.avi")]
    pub video: Option<String>,
    /// Show the same video live in a window (5.7); needs DISPLAY or WAYLAND_DISPLAY.
    #[arg(long)]
    pub windows: bool,
    /// Serve every wire live over the Foxglove WebSocket protocol on ADDR (default
    /// 127.0.0.1:8765), with the log's schemas, plus the overlay video as
    /// /camera/overlay; open it in Foxglove (Open connection). The lockstep flight is
    /// paced to the wall clock (same bits); a slow client loses messages, counted.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// Fly each of these graphs on the same scenario and seed and print one table of
    /// their tracking errors (thesis 4.6.2) and one plot of their altitude and distance
    /// against the set-point (Fig. 4.14) to DIR/compare.png with --report, else
    /// ./compare.png.
    #[arg(long, num_args = 1.., value_name = "GRAPH")]
    pub compare: Vec<String>,
    /// Write CSV samples and PNG plots (3-D trajectory, axes over time) into DIR.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Print the summary as JSON (for scripts) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Override a parameter: BLOCK.NAME=VALUE (RON), repeatable.
    #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
    pub params: Vec<Override>,
    /// Seconds after the start before the tracking statistics begin [default: 5; when
    /// given, less than --duration].
    #[arg(long, value_name = "SECONDS")]
    pub settle: Option<f64>,
    /// Truth channel (the plant's state).
    #[arg(long, default_value = "plant.state")]
    pub truth: String,
    /// Estimate channel (default: the scenario's estimator pose).
    #[arg(long)]
    pub estimate: Option<String>,
    /// Set-point channel (default: the scenario's trajectory generator).
    #[arg(long)]
    pub setpoint: Option<String>,
    /// Mission status channel.
    #[arg(long)]
    pub status: Option<String>,
    /// Run the plant and the stack in real time (rate-monotonic threads paced by the
    /// wall clock, the executor of `dart run` without --lockstep) instead of lockstep.
    /// The same seed gives the same flight whenever every deadline is met.
    #[arg(long)]
    pub realtime: bool,
    /// With --realtime: SCHED_FIFO priority of the fastest rate class (0 = normal).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u8).range(0..=99))]
    pub rt_priority: u8,
    /// Inject a fault: KIND@T[+DURATION], seconds of logical time (no duration: to the
    /// end), repeatable. Kinds: imu-nan, imu-freeze, imu-bias, imu-accel-bias,
    /// camera-stall, occlusion, flips, t265-jump, t265-lost, link-loss, link-corrupt,
    /// rx-failsafe, takeover (docs/faults.md). `--json` reports what the stack did.
    #[arg(long = "fault", value_name = "KIND@T[+DURATION]")]
    pub faults: Vec<faults::FaultArg>,
    /// Fly N missions with the seeds --seed, --seed+1, ..., each with every other option
    /// of this command, and print per axis the p50, p95 and max of their σ and the
    /// completion rate (docs/monte_carlo.md).
    #[arg(long, value_name = "N")]
    pub monte_carlo: Option<u64>,
    /// With --monte-carlo: missions flown at once [default: the available parallelism].
    #[arg(long, value_name = "J", requires = "monte_carlo")]
    pub jobs: Option<usize>,
}

impl SimArgs {
    /// `--settle`, 5 s by default.
    pub fn settle_s(&self) -> f64 {
        self.settle.unwrap_or(5.0)
    }

    /// `--duration`: 600 s by default, --settle + [`HOVER_SECONDS`] for the hover.
    pub fn duration_s(&self) -> f64 {
        self.duration
            .unwrap_or(if self.scenario == Some(Scenario::Hover) {
                self.settle_s() + HOVER_SECONDS
            } else {
                600.0
            })
    }
}

/// The summary of a simulated mission (`--json`).
#[derive(serde::Serialize)]
pub struct Summary {
    pub completed: bool,
    pub gates_crossed: Vec<u32>,
    pub sigma_truth_cm: Xyz,
    pub sigma_truth_yaw_deg: f64,
    pub sigma_estimate_cm: Xyz,
    pub sigma_estimate_yaw_deg: f64,
    pub estimator_rms_error_cm: f64,
    pub sim_seconds: f64,
    pub wall_seconds: f64,
    pub samples: usize,
    pub graph: String,
    pub seed: u64,
    /// The `--realism` profile flown (`ideal`, `thesis` or a profile file).
    pub realism: String,
    /// Per `--fault`: detection, action, largest deviation (absent without faults).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<faults::FaultReport>,
    /// How the flight ended (`--monte-carlo` names it for a mission not completed).
    #[serde(skip)]
    pub end: monte_carlo::End,
    /// What `--foxglove` served, per client (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live_view: Option<crate::foxglove::LiveReport>,
}

#[derive(serde::Serialize)]
pub struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// The channel `name` of `--what`; `given`: named on the command line, not the
/// scenario's default.
fn channel(
    rt: &Runtime,
    name: &str,
    what: &str,
    scenario: Scenario,
    given: bool,
) -> Result<usize, Error> {
    rt.channel(name).ok_or_else(|| {
        let why = if given {
            String::new()
        } else {
            format!(", the default of --scenario {},", scenario.name())
        };
        Error::Input(format!(
            "{what} channel `{name}`{why} is not an output of the graph (see --{what})"
        ))
    })
}

/// The graph to fly (loaded with the user's `--param`s) with its scenario:
/// `--scenario` when given, else the graph's (a `planner` block flies the gates, a
/// `trajectory` block the line); without GRAPH, the scenario's default graph.
fn graph_and_scenario(a: &SimArgs) -> Result<(String, Scenario, dart_framework::Graph), Error> {
    let name = match (a.graph.as_deref(), a.scenario) {
        (Some(g), _) => vision_graph(g, a.vision),
        (None, s) => vision_graph(s.unwrap_or(Scenario::Gates).defaults().graph, a.vision),
    };
    let graph = load_for_sim(a, &name, &a.params)?;
    if let Some(s) = a.scenario {
        return Ok((name, s, graph));
    }
    let has = |b: &str| graph.blocks.iter().any(|x| x.name == b);
    let s = if has("planner") {
        Scenario::Gates
    } else if has("trajectory") {
        Scenario::Line
    } else {
        return Err(Error::Input(format!(
            "{name} has neither a `planner` block (the gate mission of chapter 5) nor a \
             `trajectory` block (the line of chapter 4), so `dart sim` does not know which \
             mission it flies; give --scenario with --estimate, --setpoint and --status \
             channels of the graph, or fly it with `dart run`"
        )));
    };
    Ok((name, s, graph))
}

/// The realism profile of `--realism` for a graph that flies `scenario`: None for
/// `ideal`, the built-in file of the chapter for `thesis`, else the file given.
fn realism_profile(realism: &str, scenario: Scenario) -> Option<String> {
    match (realism, scenario) {
        ("ideal", _) => None,
        ("thesis", Scenario::Line | Scenario::Hover) => Some("realism/thesis_ch4.ron".into()),
        ("thesis", Scenario::Gates) => Some("realism/thesis_ch5.ron".into()),
        (file, _) => Some(file.to_string()),
    }
}

/// A graph source whose top file includes the graph and then the realism profile, so
/// that the profile's parameters override the graph's (docs/graphs.md: a later file
/// wins) and every error names the file it is in.
struct WithProfile<'a> {
    inner: dart_framework::graph::FsSource<'a>,
    top: String,
}

/// The name of the generated top file (`<graph> + <profile>`).
const PROFILE_TOP: &str = "<--realism>";

impl dart_framework::graph::GraphSource for WithProfile<'_> {
    fn load(&self, name: &str, from: Option<&str>) -> Result<(String, String), String> {
        if name == PROFILE_TOP && from.is_none() {
            return Ok((PROFILE_TOP.into(), self.top.clone()));
        }
        self.inner.load(name, from)
    }
}

/// Loads `name` with the realism profile `profile` merged after it.
fn load_with_profile(
    name: &str,
    profile: &str,
    overrides: &[Override],
) -> Result<dart_framework::Graph, Error> {
    let builtin = dart::load::builtin_graphs();
    let src = WithProfile {
        inner: dart_framework::graph::FsSource {
            builtin: Some(&builtin),
        },
        top: format!("(include: [{name:?}, {profile:?}])"),
    };
    Ok(dart_framework::graph::load_runnable(
        &src,
        PROFILE_TOP,
        &dart::load::registry()?,
        overrides,
    )?)
}

/// Loads a graph to fly, with the `--realism` profile; with rendered vision, an error
/// says which graphs have a `_rendered` variant.
fn load_for_sim(
    a: &SimArgs,
    name: &str,
    overrides: &[Override],
) -> Result<dart_framework::Graph, Error> {
    let loaded = load_runnable(name, overrides).and_then(|g| {
        if a.realism == "ideal" {
            return Ok(g);
        }
        let has = |b: &str| g.blocks.iter().any(|x| x.name == b);
        let scenario = a.scenario.unwrap_or(if has("planner") {
            Scenario::Gates
        } else {
            Scenario::Line
        });
        match realism_profile(&a.realism, scenario) {
            Some(p) => load_with_profile(name, &p, overrides).map_err(|e| match e {
                Error::Graph(mut es) => {
                    es.push(dart_framework::GraphError {
                        loc: None,
                        message: format!(
                            "--realism {}: the profile `{p}` is merged after `{name}`",
                            a.realism
                        ),
                    });
                    Error::Graph(es)
                }
                e => e,
            }),
            None => Ok(g),
        }
    });
    loaded.map_err(|e| match (a.vision, e) {
        (Vision::Rendered, Error::Graph(mut es)) => {
            es.push(dart_framework::GraphError {
                loc: None,
                message: "--vision rendered flies the `_rendered.ron` variant of a graph; built \
                          in: dart2_gates_rendered.ron and the chapter 4 variants \
                          dart10_fcf_cf_rendered.ron, dart10_fcf_mf_rendered.ron, \
                          dart11_scf_mf_2dof_rendered.ron, dart12_scf_mf_3dof_rendered.ron"
                    .into(),
            });
            Error::Graph(es)
        }
        (_, e) => e,
    })
}

/// Runs a simulated mission and returns its summary and samples.
pub fn simulate(a: &SimArgs) -> Result<(Summary, Vec<metrics::Sample>), Error> {
    let duration = a.duration_s();
    positive_seconds("duration", duration)?;
    if let Some(v) = a.settle
        && !(v.is_finite() && v >= 0.0 && v < duration)
    {
        return Err(Error::Input(format!(
            "--settle {}: the statistics start at --settle seconds, which must be >= 0 and \
             less than --duration {}",
            dart::error::num(v),
            dart::error::num(duration)
        )));
    }
    // a fault that starts after the run would be reported "not detected"
    if let Some(f) = a.faults.iter().find(|f| f.at >= duration) {
        return Err(Error::Input(format!(
            "--fault {}@{}: starts after the run ends (--duration {}): it would never happen",
            f.kind.name,
            dart::error::num(f.at),
            dart::error::num(duration)
        )));
    }
    if let Some(v) = a.speed
        && !(v.is_finite() && v > 0.0)
    {
        return Err(Error::Input(format!(
            "--speed {}: must be positive",
            dart::error::num(v)
        )));
    }
    let (graph_name, scenario, graph) = graph_and_scenario(a)?;
    let d = scenario.defaults();
    // the scenario's speed (--speed or its default) goes to its mission block, unless
    // a --param sets it already
    let user_set = a
        .params
        .iter()
        .any(|x| format!("{}.{}", x.block, x.param) == d.speed_param);
    let flies = graph.blocks.iter().any(|b| b.name == d.mission_block);
    let graph = match (user_set, flies, a.speed) {
        _ if scenario == Scenario::Hover => hover_graph(a, &graph_name, graph, duration)?,
        (true, ..) => graph,
        (false, true, speed) => {
            let speed = speed.unwrap_or(d.speed);
            let o = format!("{}={speed:?}", d.speed_param)
                .parse::<Override>()
                .map_err(Error::input)?;
            let mut overrides = a.params.clone();
            overrides.insert(0, o);
            load_for_sim(a, &graph_name, &overrides).map_err(|e| match (a.speed, e) {
                // the override is the --speed the user gave: name the flag
                (Some(v), Error::Graph(es)) => Error::Input(format!(
                    "--speed {}: {}",
                    dart::error::num(v),
                    es.iter()
                        .map(|e| e.message.as_str())
                        .collect::<Vec<_>>()
                        .join("; ")
                )),
                (_, e) => e,
            })?
        }
        (false, false, Some(_)) => {
            return Err(Error::Input(format!(
                "--speed sets `{}`, but {graph_name} has no block `{}` (is --scenario {} \
                 right for this graph?)",
                d.speed_param,
                d.mission_block,
                scenario.name()
            )));
        }
        (false, false, None) => graph,
    };
    let graph = faults::apply(graph, &a.faults, &a.params)?;
    let end_tick = duration_ticks(&graph.time, "duration", duration)?;
    let base_hz = graph.time.base_hz;
    let mut rt = Runtime::new(graph, a.seed).map_err(Error::input)?;
    let names = [
        a.estimate.as_deref().unwrap_or(d.estimate),
        a.setpoint.as_deref().unwrap_or(d.setpoint),
        a.status.as_deref().unwrap_or(d.status),
    ];
    let ch = Channels {
        truth: channel(&rt, &a.truth, "truth", scenario, true)?,
        estimate: channel(&rt, names[0], "estimate", scenario, a.estimate.is_some())?,
        setpoint: channel(&rt, names[1], "setpoint", scenario, a.setpoint.is_some())?,
        // a graph may have no mission status; a --status that names nothing is an error
        status: match &a.status {
            Some(_) => Some(channel(&rt, names[2], "status", scenario, true)?),
            None => rt.channel(names[2]),
        },
    };
    // the display reads the scenario's estimate, set-point and status channels
    let mut video = display::open(&rt.graph, a.video.as_deref(), a.windows, &names)?;
    let mut live = crate::foxglove::open(&rt.graph, a.foxglove.as_deref(), &names, !a.realtime)?;
    let mut tracker = Tracker::new(ch, base_hz);
    let mut watch = (!a.faults.is_empty()).then(|| {
        faults::FaultWatch::new(
            faults::WatchChannels::new(&rt, ch.truth, ch.setpoint),
            base_hz,
            &a.faults,
        )
    });
    let mut rec = match &a.record {
        Some(p) => Some(create_log(p, &rt.graph, a.seed, &[])?),
        None => None,
    };
    let wall = std::time::Instant::now();
    if a.realtime {
        let mut ex = realtime_executor(a, rt.graph.clone())?;
        let mut mission_end = EndAfterMission {
            status: ch.status,
            complete_at: None,
            stop: ex.stop_handle(),
            base_hz,
            linger: 3.0,
        };
        let mut obs = Fanout::new()
            .with(&mut tracker)
            .with(rec.as_mut())
            .with(video.as_mut())
            .with(watch.as_mut())
            .with(live.as_mut())
            .with(&mut mission_end);
        let report = ex.run(end_tick, Some(&mut obs));
        if !a.json {
            eprint!("{}", report.summary());
        }
        let end = report.end;
        if let Some(r) = rec.as_mut() {
            r.finish(&end)
                .map_err(|e| Error::Run(format!("--record {e}")))?;
        }
        display::close(video, a.video.as_deref())?;
        let live = crate::foxglove::close(live);
        if let RunEnd::Fault(f) = &end {
            return Err(Error::run(f));
        }
        let mut s = summarize(
            a,
            (graph_name, scenario, end_tick),
            &tracker,
            watch.as_ref(),
            &end,
            base_hz,
            wall,
        );
        s.0.live_view = live;
        return Ok(s);
    }
    let bar = progress_bar(a, end_tick, base_hz);
    let chunk = base_hz; // one logical second per chunk
    let mut end = RunEnd::Duration { tick: 0 };
    let linger = 3.0; // seconds of hover recorded after mission complete
    while rt.now() < end_tick {
        let until = (rt.now() + chunk).min(end_tick);
        let mut obs = Fanout::new()
            .with(&mut tracker)
            .with(rec.as_mut())
            .with(video.as_mut())
            .with(watch.as_mut())
            .with(live.as_mut());
        end = rt.run_until(until, &mut obs);
        if let Some(b) = &bar {
            b.set_position(rt.now() / base_hz);
        }
        let done_long_ago = tracker
            .complete_at
            .is_some_and(|t| rt.now() as f64 / base_hz as f64 >= t + linger);
        if matches!(end, RunEnd::Stopped { .. } | RunEnd::Fault(_)) || done_long_ago {
            break;
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if let Some(r) = rec.as_mut() {
        r.finish(&end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
    }
    display::close(video, a.video.as_deref())?;
    let live = crate::foxglove::close(live);
    if let RunEnd::Fault(f) = &end {
        return Err(Error::run(f));
    }
    let mut s = summarize(
        a,
        (graph_name, scenario, end_tick),
        &tracker,
        watch.as_ref(),
        &end,
        base_hz,
        wall,
    );
    s.0.live_view = live;
    Ok(s)
}

/// `--scenario hover`: the line graph `name` with its line started after the run ends
/// (`trajectory.start_time`), so the drone holds the line's start point throughout.
fn hover_graph(
    a: &SimArgs,
    name: &str,
    graph: dart_framework::Graph,
    duration: f64,
) -> Result<dart_framework::Graph, Error> {
    if let Some(v) = a.speed {
        return Err(Error::Input(format!(
            "--speed {}: --scenario hover holds the start point of the line, it has no speed",
            dart::error::num(v)
        )));
    }
    if !graph.blocks.iter().any(|b| b.name == "trajectory") {
        return Err(Error::Input(format!(
            "--scenario hover holds the start point of the chapter 4 line, but {name} has no \
             `trajectory` block (fly dart10_fcf_cf, dart10_fcf_mf, dart11_scf_mf_2dof or \
             dart12_scf_mf_3dof)"
        )));
    }
    if a.params
        .iter()
        .any(|x| x.block == "trajectory" && x.param == "start_time")
    {
        return Err(Error::Input(
            "--param trajectory.start_time: --scenario hover never starts the line; fly \
             --scenario line to start it"
                .into(),
        ));
    }
    let o = format!("trajectory.start_time={:?}", duration + 1.0)
        .parse::<Override>()
        .map_err(Error::input)?;
    let mut overrides = a.params.clone();
    overrides.insert(0, o);
    load_for_sim(a, name, &overrides)
}

/// The summary and samples of a finished flight. The hover has no mission to complete:
/// it is complete when it was held to the end of the run (`end_tick`) and the drone is
/// within 0.5 m of the set-point there.
fn summarize(
    a: &SimArgs,
    (graph_name, scenario, end_tick): (String, Scenario, Tick),
    tracker: &Tracker,
    watch: Option<&faults::FaultWatch>,
    end: &RunEnd,
    base_hz: u64,
    wall: std::time::Instant,
) -> (Summary, Vec<metrics::Sample>) {
    let (mut summary, samples) = summary_of(
        a.settle_s(),
        a.seed,
        graph_name,
        tracker,
        end,
        base_hz,
        wall,
    );
    summary.faults = watch.map(faults::FaultWatch::reports).unwrap_or_default();
    summary.realism = a.realism.clone();
    if scenario == Scenario::Hover {
        summary.completed = matches!(end, RunEnd::Duration { .. })
            && end.tick() >= end_tick
            && summary.samples >= 2
            && metrics::ended_on_target(&tracker.samples, 0.5);
    }
    (summary, samples)
}

/// [`summarize`] without the arguments of `dart sim` (`dart sim-server` too).
pub(crate) fn summary_of(
    settle_s: f64,
    seed: u64,
    graph_name: String,
    tracker: &Tracker,
    end: &RunEnd,
    base_hz: u64,
    wall: std::time::Instant,
) -> (Summary, Vec<metrics::Sample>) {
    let sim_seconds = end.tick() as f64 / base_hz as f64;
    let to = tracker.complete_at.unwrap_or(sim_seconds);
    let f: Figures = metrics::figures(&tracker.samples, settle_s, to);
    let summary = Summary {
        // complete per the mission status, and physically there at the end
        completed: tracker.status.complete && metrics::ended_on_target(&tracker.samples, 0.5),
        gates_crossed: tracker.crossed.clone(),
        sigma_truth_cm: Xyz {
            x: f.truth.x,
            y: f.truth.y,
            z: f.truth.z,
        },
        sigma_truth_yaw_deg: f.truth.yaw_deg,
        sigma_estimate_cm: Xyz {
            x: f.estimate.x,
            y: f.estimate.y,
            z: f.estimate.z,
        },
        sigma_estimate_yaw_deg: f.estimate.yaw_deg,
        estimator_rms_error_cm: f.estimator_rms_cm,
        sim_seconds,
        wall_seconds: wall.elapsed().as_secs_f64(),
        samples: f.samples,
        graph: graph_name,
        seed,
        realism: "ideal".into(),
        faults: Vec::new(),
        end: monte_carlo::End::of(tracker, end),
        live_view: None,
    };
    (summary, tracker.samples.clone())
}

/// Ends a real-time run `linger` seconds of logical time after the mission reported
/// complete (what the lockstep loop checks on the tracker between chunks).
struct EndAfterMission {
    status: Option<usize>,
    complete_at: Option<f64>,
    stop: dart_framework::exec::StopHandle,
    base_hz: u64,
    linger: f64,
}

impl Observer for EndAfterMission {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let t = tick as f64 / self.base_hz as f64;
        if Some(ch) == self.status
            && self.complete_at.is_none()
            && slot
                .as_any()
                .downcast_ref::<Slot<MissionStatus>>()
                .is_some_and(|s| s.value.complete)
        {
            self.complete_at = Some(t);
        }
        if self.complete_at.is_some_and(|c| t >= c + self.linger) {
            self.stop.interrupt();
        }
    }
}

/// The real-time executor of `--realtime`, with Ctrl-C / SIGTERM ending the run.
fn realtime_executor(
    a: &SimArgs,
    graph: dart_framework::Graph,
) -> Result<dart_framework::exec::RtExecutor, Error> {
    use dart_framework::exec::{RtConfig, RtExecutor};
    let cfg = RtConfig {
        priority: (a.rt_priority > 0).then_some(i32::from(a.rt_priority)),
        ..RtConfig::default()
    };
    let ex = RtExecutor::new(graph, a.seed, cfg).map_err(Error::input)?;
    for w in ex.warnings() {
        eprintln!("warning: {w}");
    }
    dart::on_interrupt(ex.stop_handle());
    Ok(ex)
}

fn progress_bar(a: &SimArgs, end_tick: Tick, base_hz: u64) -> Option<indicatif::ProgressBar> {
    if a.json || !std::io::stdout().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(end_tick / base_hz);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} simulated {pos}/{len} s {wide_bar} {elapsed}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(b)
}

pub(crate) fn table(s: &Summary, settle: f64) -> String {
    let mut t = String::new();
    t.push_str(&format!(
        "DART simulated mission: {} (seed {}, realism {}), {:.1} s simulated in {:.2} s\n",
        s.graph, s.seed, s.realism, s.sim_seconds, s.wall_seconds
    ));
    t.push_str(&format!(
        "outcome: {}; gates crossed in order: {:?}\n\n",
        if s.completed {
            "mission complete"
        } else {
            "NOT complete"
        },
        s.gates_crossed
    ));
    for f in &s.faults {
        let window = match f.duration_s {
            Some(d) => format!("{} s for {} s", f.at_s, d),
            None => format!("{} s to the end", f.at_s),
        };
        let detected = match (f.detected_at_s, &f.detected_by) {
            (Some(t), Some(by)) => format!("detected at {t:.3} s by {by}"),
            _ => "not detected".to_string(),
        };
        t.push_str(&format!(
            "fault {} at {window}: {detected}; actions: {}; largest deviation {:.1} cm{}\n",
            f.kind,
            if f.actions.is_empty() {
                "none".to_string()
            } else {
                f.actions.join(", ")
            },
            f.max_deviation_cm,
            if f.ground_contact {
                "; GROUND CONTACT"
            } else {
                ""
            }
        ));
    }
    if !s.faults.is_empty() {
        t.push('\n');
    }
    if s.samples < 2 {
        // (4.22) needs two samples; no NaN table
        t.push_str(&format!(
            "no tracking statistics yet: {} samples with a valid estimate from --settle \
             {settle} s to the end of the flight ({:.1} s); the standard deviation (4.22) \
             needs at least 2\n",
            s.samples, s.sim_seconds
        ));
        return t;
    }
    t.push_str("standard deviation of the tracking error (4.22), against the set-point\n");
    t.push_str("                     x horiz. (cm)  y alt. (cm)  z dist. (cm)  yaw (deg)\n");
    t.push_str(&format!(
        "estimate - setpoint  {:>13.3}  {:>11.3}  {:>12.3}  {:>9.3}\n",
        s.sigma_estimate_cm.x,
        s.sigma_estimate_cm.y,
        s.sigma_estimate_cm.z,
        s.sigma_estimate_yaw_deg
    ));
    t.push_str(&format!(
        "truth - setpoint     {:>13.3}  {:>11.3}  {:>12.3}  {:>9.3}\n",
        s.sigma_truth_cm.x, s.sigma_truth_cm.y, s.sigma_truth_cm.z, s.sigma_truth_yaw_deg
    ));
    t.push_str(&format!(
        "estimator RMS error against truth: {:.3} cm over {} samples\n",
        s.estimator_rms_error_cm, s.samples
    ));
    t
}

pub fn sim(a: SimArgs) -> Result<Exit, Error> {
    if let Some(n) = a.monte_carlo {
        return monte_carlo::monte_carlo(&a, n);
    }
    if !a.compare.is_empty() {
        return compare::compare(&a);
    }
    // the report directory must exist before the flight, not fail after it
    if let Some(dir) = &a.report {
        dart::output::create_dir("--report", dir)?;
    }
    let (summary, samples) = simulate(&a)?;
    if let Some(dir) = &a.report {
        let failed = |e: String| Error::Run(format!("--report {}: {e}", dir.display()));
        let at = |path: std::path::PathBuf| {
            move |e: csv::Error| failed(format!("{}: {e}", path.display()))
        };
        let csv = dir.join("samples.csv");
        report::write_csv(&csv, &samples).map_err(at(csv))?;
        let gates = report::gates_of(&load_runnable(&summary.graph, &a.params)?);
        report::plot_3d(
            &dir.join("trajectory_3d.png"),
            &samples,
            &summary.graph,
            &gates,
        )
        .map_err(|e| failed(e.to_string()))?;
        let crossed = report::crossings(&samples, &gates);
        let csv = dir.join("crossings.csv");
        report::write_crossings(&csv, &crossed).map_err(at(csv))?;
        report::plot_axes(&dir.join("axes.png"), &samples, &crossed)
            .map_err(|e| failed(e.to_string()))?;
        let json = serde_json::to_string_pretty(&summary).map_err(Error::run)?;
        std::fs::write(dir.join("summary.json"), json).map_err(|e| failed(e.to_string()))?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).map_err(Error::run)?
        );
    } else {
        print!("{}", table(&summary, a.settle_s()));
        if let Some(dir) = &a.report {
            println!("report written to {}", dir.display());
        }
    }
    Ok(if summary.completed {
        Exit::Ok
    } else {
        Exit::Negative
    })
}
