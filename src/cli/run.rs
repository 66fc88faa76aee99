//! `dart run`.

use clap::Args;
use dart::load::{duration_ticks, load_runnable, positive_seconds};
use dart::output::create_log;
use dart::{Error, Exit, display};
use dart_framework::exec::{Fanout, RtConfig, RtExecutor, RunEnd, Runtime};
use dart_framework::graph::Override;

#[derive(Args)]
pub struct RunArgs {
    /// Graph file (RON), or the name of a built-in graph (see `graphs/files/`).
    pub graph: String,
    /// Lockstep execution: one thread, virtual clock, as fast as possible, bit-exact.
    /// Without it the graph runs in real time (rate-monotonic threads on the wall clock,
    /// same results as lockstep when every deadline is met; Ctrl-C ends the run cleanly).
    #[arg(long)]
    pub lockstep: bool,
    /// Real time: SCHED_FIFO priority of the fastest rate class (slower classes get one
    /// less each, at least 1); 0 = normal scheduling.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u8).range(0..=99))]
    pub rt_priority: u8,
    /// Real time: lock all memory (mlockall) before starting.
    #[arg(long)]
    pub mlockall: bool,
    /// Real time: pin the real-time threads to this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// Real time: print the active threads with expected and measured rates every second.
    #[arg(long = "displaySampleTime")]
    pub display_sample_time: bool,
    /// Logical duration in seconds (the run also ends when a block signals mission end).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Seed of every block's random generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Record to this MCAP log (every output wire, or those of --wires).
    #[arg(long, value_name = "LOG")]
    pub record: Option<String>,
    /// Comma-separated outputs to record (`block.port`); source outputs are always recorded.
    #[arg(long, value_delimiter = ',', requires = "record")]
    pub wires: Vec<String>,
    /// Write the processed video with the telemetry overlay of the thesis (Fig. 5.8:
    /// current gate and endpoints, position, error vector, attitude, flight mode,
    /// detected markers) as an MJPG AVI (660x660, at the camera's rate). One frame per
    /// published camera image (else per MarkerDetections, on black). `--rec` is the
    /// thesis's name of this flag (not to be confused with `--record`, the log).
    #[arg(long, visible_alias = "rec", value_name = "FILE.avi")]
    pub video: Option<String>,
    /// Show the processed video with the overlay live in a window (5.7). Needs a
    /// display (DISPLAY or WAYLAND_DISPLAY); refreshed at every frame, non-blocking.
    #[arg(long)]
    pub windows: bool,
    /// Serve every wire live over the Foxglove WebSocket protocol on ADDR (default
    /// 127.0.0.1:8765), with the log's schemas, plus the overlay video as
    /// /camera/overlay; open it in Foxglove (Open connection). A lockstep run is paced to
    /// the wall clock. Never blocks the run: what a slow client cannot take is dropped
    /// and counted.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// Override a parameter: BLOCK.NAME=VALUE (VALUE in RON syntax), repeatable.
    #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
    pub params: Vec<Override>,
    /// Real time: exit with status 3 when the run was not reproducible (a deadline
    /// missed with a read affected, a late source sample, an overwritten slot), so that
    /// a run on the target can gate a regression test.
    #[arg(long)]
    pub strict: bool,
    /// Hardware in the loop (docs/hil.md): feed every device node of the graph (and each
    /// block the simulator models) over UDP from `dart sim-server` at ADDR (host:port),
    /// instead of from its device. With --lockstep the two sides run window by window
    /// and the logs equal the in-process run of the server's mission; without it the
    /// graph runs in real time and late or lost samples are counted.
    #[arg(long, value_name = "ADDR")]
    pub sim: Option<String>,
    /// With --sim: end the run when the simulator sends nothing for this long, seconds.
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS")]
    pub sim_timeout: f64,
    /// With --sim: test shim on what this side sends
    /// (`loss=0.1,reorder=0.05,dup=0.02,delay=5ms`).
    #[arg(long, value_name = "FAULTS")]
    pub net_faults: Option<dart::hil::link::NetFaults>,
}

pub fn run(a: RunArgs) -> Result<Exit, Error> {
    positive_seconds("duration", a.duration)?;
    let graph = load_runnable(&a.graph, &a.params)?;
    let end_tick = duration_ticks(&graph.time, "duration", a.duration)?;
    if let Some(addr) = &a.sim {
        let link = super::hil_run::SimLink {
            addr,
            timeout: dart::load::timeout_seconds("sim-timeout", a.sim_timeout)?,
            faults: a.net_faults.unwrap_or_default(),
            record: a.record.as_deref(),
            wires: &a.wires,
            realtime: !a.lockstep,
        };
        return super::hil_run::run(&a.graph, graph, a.seed, a.duration, &link);
    }
    let mut video = display::open(&graph, a.video.as_deref(), a.windows, &[])?;
    let mut live = crate::foxglove::open(&graph, a.foxglove.as_deref(), &[], a.lockstep)?;
    if !a.lockstep {
        let r = run_realtime(&a, graph, end_tick, video.as_mut(), live.as_mut());
        display::close(video, a.video.as_deref())?;
        crate::foxglove::close(live);
        return r;
    }
    super::drivers::refuse_lockstep(&a.graph, &graph)?;
    let mut rt = Runtime::new(graph, a.seed).map_err(Error::input)?;
    let started = std::time::Instant::now();
    let end = match &a.record {
        Some(path) => {
            let mut rec = create_log(path, &rt.graph, a.seed, &a.wires)?;
            let end = rt.run_until(
                end_tick,
                &mut Fanout::new()
                    .with(&mut rec)
                    .with(video.as_mut())
                    .with(live.as_mut()),
            );
            rec.finish(&end)
                .map_err(|e| Error::Run(format!("--record {e}")))?;
            eprintln!("recorded {} messages to {path}", rec.messages);
            end
        }
        None => rt.run_until(
            end_tick,
            &mut Fanout::new().with(video.as_mut()).with(live.as_mut()),
        ),
    };
    display::close(video, a.video.as_deref())?;
    crate::foxglove::close(live);
    let wall = started.elapsed().as_secs_f64();
    let sim = rt.graph.time.seconds(end.tick());
    match &end {
        RunEnd::Duration { .. } => eprintln!("ran {sim:.3} s of logical time in {wall:.3} s"),
        RunEnd::Stopped { reason, .. } => {
            eprintln!("stopped at {sim:.3} s ({reason}) after {wall:.3} s")
        }
        RunEnd::Fault(f) => return Err(Error::run(f)),
    }
    Ok(Exit::Ok)
}

fn run_realtime(
    a: &RunArgs,
    graph: dart_framework::Graph,
    end_tick: dart_framework::Tick,
    video: Option<&mut dart_vision::display::Display>,
    live: Option<&mut crate::foxglove::LiveView>,
) -> Result<Exit, Error> {
    let cfg = RtConfig {
        priority: (a.rt_priority > 0).then_some(i32::from(a.rt_priority)),
        mlockall: a.mlockall,
        cpu: a.cpu,
        display: a.display_sample_time,
        ..RtConfig::default()
    };
    let mut ex = RtExecutor::new(graph, a.seed, cfg).map_err(Error::input)?;
    for w in ex.warnings() {
        eprintln!("warning: {w}");
    }
    // the devices of every driver node first: an error names the device and the graph
    // line, and no log is created (nor an old one overwritten) for a run that cannot start
    let drivers = dart_framework::driver::start(&mut ex, None)?;
    let mut rec = match &a.record {
        Some(path) => match create_log(path, &ex.graph, a.seed, &a.wires) {
            Ok(r) => Some(r),
            Err(e) => {
                drivers.stop();
                return Err(e);
            }
        },
        None => None,
    };
    dart::on_interrupt(ex.stop_handle());
    eprintln!(
        "running {} in real time for {} s (Ctrl-C to stop)",
        a.graph, a.duration
    );
    // the observer runs on this thread, in tick order: the display sees what lockstep sees
    let mut obs = Fanout::new().with(rec.as_mut()).with(video).with(live);
    let report = if obs.is_empty() {
        ex.run(end_tick, None)
    } else {
        ex.run(end_tick, Some(&mut obs))
    };
    for w in drivers.stop() {
        eprintln!("warning: {w}");
    }
    if let (Some(r), Some(path)) = (rec.as_mut(), &a.record) {
        r.finish(&report.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
        eprintln!("recorded {} messages to {path}", r.messages);
    }
    eprint!("{}", report.summary());
    let sim = report.base_hz as f64;
    match &report.end {
        RunEnd::Duration { tick } => {
            eprintln!("ran {:.3} s in real time", *tick as f64 / sim)
        }
        RunEnd::Stopped { tick, reason } => {
            eprintln!("stopped at {:.3} s ({reason})", *tick as f64 / sim)
        }
        RunEnd::Fault(f) => return Err(Error::run(f)),
    }
    if a.strict && !report.reproducible() {
        eprintln!("error: --strict: the run was not reproducible (see the summary above)");
        return Ok(Exit::NotReproducible);
    }
    Ok(Exit::Ok)
}
