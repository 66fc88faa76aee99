//! `dart node GRAPH --process NAME`: one process of a multi-process run (started by
//! `dart launch`, or by hand / a systemd unit with the launcher's environment).

use clap::Args;
use dart::load::{duration_ticks, load_runnable, positive_seconds};
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::exec::ipc::{
    self, IpcError, Plan, Up, Worker, run_realtime_recorder, run_realtime_worker_hooked,
    run_recorder, wait_stop,
};
use dart_framework::exec::{Observer, RtConfig, Runtime};
use dart_framework::graph::Override;
use dart_framework::record::McapRecorder;

/// What `dart launch` and `dart node` share: the run both must agree on.
#[derive(Args, Clone)]
pub struct RunShape {
    /// Graph file (RON), or the name of a built-in graph.
    pub graph: String,
    /// Lockstep execution across processes (virtual clock, bit-identical to `dart run
    /// --lockstep`); without it every process runs in real time from one start time.
    #[arg(long)]
    pub lockstep: bool,
    /// Logical duration in seconds (the run also ends when a block signals mission end).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Seed of every block's random generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override a parameter: BLOCK.NAME=VALUE (VALUE in RON syntax), repeatable.
    #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
    pub params: Vec<Override>,
    /// Record every process's publications to this MCAP log, written by the graph's
    /// recorder process (`recorder:`, default `log`).
    #[arg(long, value_name = "LOG", conflicts_with = "record_each")]
    pub record: Option<String>,
    /// Every process records its own publications to DIR/PROCESS.mcap (no recorder
    /// process); `dart log merge DIR/*.mcap -o LOG` makes them one log.
    #[arg(long, value_name = "DIR")]
    pub record_each: Option<String>,
    /// Real time: SCHED_FIFO priority of the fastest rate class of each process (slower
    /// classes get one less each, at least 1); 0 = normal scheduling.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u8).range(0..=99))]
    pub rt_priority: u8,
}

impl RunShape {
    /// The arguments that give the same shape to a `dart node`.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec![
            self.graph.clone(),
            "--duration".into(),
            self.duration.to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--rt-priority".into(),
            self.rt_priority.to_string(),
        ];
        if self.lockstep {
            a.push("--lockstep".into());
        }
        for p in &self.params {
            a.push("--param".into());
            a.push(format!("{}.{}={}", p.block, p.param, p.value));
        }
        if let Some(r) = &self.record {
            a.push("--record".into());
            a.push(r.clone());
        }
        if let Some(d) = &self.record_each {
            a.push("--record-each".into());
            a.push(d.clone());
        }
        a
    }

    /// `--record-each DIR`: the log of process `name` (DIR/NAME.mcap).
    pub fn each_log(&self, name: &str) -> Option<std::path::PathBuf> {
        self.record_each
            .as_ref()
            .map(|d| std::path::Path::new(d).join(format!("{name}.mcap")))
    }

    /// The graph, its plan and the end tick.
    pub fn load(&self) -> Result<(dart_framework::Graph, Plan, dart_framework::Tick), Error> {
        positive_seconds("duration", self.duration)?;
        let graph = load_runnable(&self.graph, &self.params)?;
        // `dart launch --sim`: placed for the HIL link (docs/hil.md)
        let graph = dart::hil::launch::place_from_env(graph).map_err(Error::Input)?;
        let end = duration_ticks(&graph.time, "duration", self.duration)?;
        let plan = Plan::new(&graph, self.seed, self.record.is_some())?;
        Ok((graph, plan, end))
    }
}

#[derive(Args)]
pub struct NodeArgs {
    #[command(flatten)]
    pub shape: RunShape,
    /// The process of the graph this node runs (`process:` of its blocks, or the
    /// recorder).
    #[arg(long, value_name = "NAME")]
    pub process: String,
    /// Started by hand or by a systemd unit, not by `dart launch`: the run's iceoryx2
    /// domain, the same for every node and the coordinator (`dart launch GRAPH --domain
    /// PREFIX --attach`). The node waits for the coordinator, announces itself and
    /// starts with the others.
    #[arg(long, value_name = "PREFIX")]
    pub domain: Option<String>,
    /// With --domain: how long to wait for the coordinator, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 120.0)]
    pub wait: f64,
}

/// `--domain`: waits for the coordinator of the domain to have created the run's
/// services, then sets the environment a launcher sets for the nodes it spawns.
fn join_by_hand(
    a: &NodeArgs,
    prefix: &str,
    w: usize,
    workers: usize,
    hash: u64,
) -> Result<(), Error> {
    dart_framework::exec::ipc::Domain::join(prefix).map_err(Error::input)?;
    if !(a.wait.is_finite() && a.wait > 0.0 && a.wait <= 86_400.0) {
        return Err(format!("--wait {} must be a positive number of seconds", a.wait).into());
    }
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(a.wait);
    let mut said = false;
    while !ipc::is_open(prefix) {
        if std::time::Instant::now() >= end {
            return Err(Error::Run(format!(
                "[{}] no coordinator in domain `{prefix}` within {} s (start `dart launch {} \
                 --domain {prefix} --attach` with the same run options)",
                a.process, a.wait, a.shape.graph
            )));
        }
        if !said {
            eprintln!(
                "[{}] waiting for the coordinator of domain `{prefix}` (dart launch {} --domain {prefix} --attach)",
                a.process, a.shape.graph
            );
            said = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // SAFETY: no thread of this process runs yet (nothing has been started before the
    // run), so nothing reads the environment concurrently.
    unsafe {
        std::env::set_var(ipc::PREFIX_ENV, prefix);
        if let Some(pid) = ipc::coordinator_pid(prefix) {
            std::env::set_var(ipc::COORDINATOR_ENV, pid.to_string());
        }
        std::env::set_var(ipc::WORKER_ENV, w.to_string());
        std::env::set_var(ipc::WORKERS_ENV, workers.to_string());
        std::env::set_var(ipc::GRAPH_ENV, format!("{hash:016x}"));
    }
    Ok(())
}

pub fn node(a: NodeArgs) -> Result<Exit, Error> {
    // a Ctrl-C at the terminal reaches the whole process group: the launcher ends the
    // run and tells every node when
    // SAFETY: setting a signal's disposition to SIG_IGN before any thread starts.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
    }
    let (mut graph, plan, end) = a.shape.load()?;
    if !a.shape.lockstep {
        // `dart launch --sim` in real time: the blocks the server models are fed (after
        // the plan, which every process and the launcher make alike)
        dart::hil::launch::feed_from_env(&mut graph).map_err(Error::Input)?;
    }
    let Some(w) = plan.index(&a.process) else {
        let recorder = if a.shape.record.is_none() && graph.recorder.as_deref() == Some(&a.process)
        {
            " (it is the recorder: it runs only when the run records, --record)"
        } else {
            ""
        };
        return Err(format!(
            "graph `{}` has no process `{}`{recorder}; its processes: {}",
            a.shape.graph,
            a.process,
            plan.processes.join(", ")
        )
        .into());
    };
    if let (None, Some(d)) = (Worker::env_index(), &a.domain) {
        join_by_hand(&a, d, w, plan.processes.len(), plan.hash)?;
    }
    let Some((index, workers)) = Worker::env_index() else {
        return Err(format!(
            "`dart node` runs one process of a run that `dart launch` coordinates: \
             start it with `dart launch {}` (the launcher sets {} and the worker index), \
             or by hand with --domain PREFIX beside `dart launch {} --domain PREFIX --attach`",
            a.shape.graph,
            ipc::PREFIX_ENV,
            a.shape.graph
        )
        .into());
    };
    if index != w || workers != plan.processes.len() {
        return Err(format!(
            "process `{}` is worker {w} of {} in graph `{}`, but the launcher started this \
             node as worker {index} of {workers}: not the same graph or placement",
            a.process,
            plan.processes.len(),
            a.shape.graph
        )
        .into());
    }
    let tag = format!("[{}]", a.process);
    if !a.shape.lockstep && Some(w) != plan.recorder {
        // the control thread owns the worker's control ports (they are not Send)
        let cfg = RtConfig {
            priority: (a.shape.rt_priority > 0).then_some(i32::from(a.shape.rt_priority)),
            ..RtConfig::default()
        };
        let mut rec = own_log(&a, &graph, &plan, w)?;
        let base_hz = graph.time.base_hz;
        // `dart launch --sim`: the process that holds the HIL link
        let mut bridge = super::hil_rt::RtBridge::from_env(&plan.processes[w])?;
        let r = run_realtime_worker_hooked(
            &plan,
            w,
            graph,
            a.shape.seed,
            cfg,
            end,
            rec.as_mut().map(|r| r as &mut dyn Observer),
            bridge.as_mut().map(|b| b as &mut dyn ipc::RunHook),
        );
        return match r {
            Ok(Some(e)) => {
                for line in e.report.summary().lines() {
                    eprintln!("{tag} {line}");
                }
                if let Some(b) = &bridge {
                    b.finish(&e.report, base_hz)
                        .map_err(|e| Error::Run(format!("{tag} {e}")))?;
                }
                if let Some(r) = rec {
                    finish_own_log(r, &e.report.end, &a, &plan, w)?;
                }
                Ok(Exit::Ok)
            }
            Ok(None) => Ok(Exit::Ok),
            Err(e) => Err(Error::Run(format!("{tag} {e}"))),
        };
    }
    let (_domain, mut worker) = Worker::from_env(plan.hash).map_err(Error::input)?;
    match run(&a, graph, &plan, end, &mut worker) {
        Ok(()) => Ok(Exit::Ok),
        Err(e) => {
            let _ = worker.send(Up::Failed {
                index: w,
                reason: e.to_string(),
            });
            Err(match e {
                Error::Input(m) => Error::Input(format!("{tag} {m}")),
                e => Error::Run(format!("{tag} {e}")),
            })
        }
    }
}

fn run(
    a: &NodeArgs,
    graph: dart_framework::Graph,
    plan: &Plan,
    end: dart_framework::Tick,
    worker: &mut Worker,
) -> Result<(), Error> {
    let w = worker.index();
    let ipc = |e: IpcError| Error::Run(e.to_string());
    if !a.shape.lockstep {
        // the real-time recorder (real-time workers do not come here)
        let path = a
            .shape
            .record
            .as_deref()
            .ok_or("the recorder process runs only with --record")?;
        let mut rec = create_log(path, &graph, a.shape.seed, &[])?;
        let base = graph.time.base_hz;
        let Some(r) = run_realtime_recorder(worker, plan, &mut rec, base, end).map_err(ipc)? else {
            return Ok(());
        };
        rec.finish(&r.end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
        let mut summary = format!("{} publications recorded", r.written);
        if r.lost > 0 {
            summary.push_str(&format!(", {} LOST (recording incomplete)", r.lost));
        }
        worker
            .send(Up::Done {
                index: w,
                tick: r.end.tick(),
                exact: r.lost == 0,
                summary,
            })
            .map_err(ipc)?;
        wait_stop(worker).map_err(ipc)?;
        return Ok(());
    }
    if Some(w) == plan.recorder {
        let path = a
            .shape
            .record
            .as_deref()
            .ok_or("the recorder process runs only with --record")?;
        let mut rec = create_log(path, &graph, a.shape.seed, &[])?;
        let Some((run_end, we)) = run_recorder(worker, plan, &mut rec, end).map_err(ipc)? else {
            return Ok(());
        };
        rec.finish(&run_end)
            .map_err(|e| Error::Run(format!("--record {e}")))?;
        worker
            .send(Up::Done {
                index: w,
                tick: we.done,
                exact: true,
                summary: format!(
                    "{} windows, {} publications, {}",
                    we.windows, we.publications, we.cost
                ),
            })
            .map_err(ipc)?;
    } else {
        let mut rec = own_log(a, &graph, plan, w)?;
        let mut rt = Runtime::new_placed(graph, a.shape.seed, |b| plan.block_process[b] == w)
            .map_err(Error::input)?;
        let obs = rec.as_mut().map(|r| r as &mut dyn Observer);
        // `dart launch --sim`: the process that holds the HIL link
        let mut bridge = dart::hil::launch::bridge_from_env(&mut rt, &plan.processes[w])
            .map_err(Error::Input)?;
        let hook = bridge.as_mut().map(|b| b as &mut dyn ipc::WindowHook);
        let r = ipc::run_worker_hooked(worker, plan, rt, end, obs, hook);
        if let Some(b) = &bridge {
            eprintln!("{}", b.summary());
        }
        let Some(we) = r.map_err(ipc)? else {
            return Ok(());
        };
        if let Some(r) = rec {
            finish_own_log(r, &we.run_end(end), a, plan, w)?;
        }
        worker
            .send(Up::Done {
                index: w,
                tick: we.done,
                exact: true,
                summary: format!(
                    "{} windows, {} publications, {}",
                    we.windows, we.publications, we.cost
                ),
            })
            .map_err(ipc)?;
    }
    wait_stop(worker).map_err(ipc)?;
    Ok(())
}

type OwnLog = McapRecorder<std::io::BufWriter<std::fs::File>>;

/// `--record-each DIR`: the log of this process's own publications, DIR/PROCESS.mcap
/// (every channel whose producer runs here, and no other: the logs of a run do not
/// overlap, `dart log merge` joins them).
fn own_log(
    a: &NodeArgs,
    graph: &dart_framework::Graph,
    plan: &Plan,
    w: usize,
) -> Result<Option<OwnLog>, Error> {
    let Some(path) = a.shape.each_log(&a.process) else {
        return Ok(None);
    };
    dart_framework::files::check_seekable_output(&path)
        .map_err(|e| Error::Input(format!("--record-each {}: {e}", path.display())))?;
    let file = std::fs::File::create(&path)
        .map_err(|e| Error::Input(format!("--record-each {}: {e}", path.display())))?;
    let keep = |c: usize| plan.channels[c].producer == w;
    let mut rec =
        McapRecorder::new_channels(std::io::BufWriter::new(file), graph, a.shape.seed, &keep)
            .map_err(|e| Error::Input(format!("--record-each {}: {e}", path.display())))?;
    rec.set_platform(dart::load::platform());
    Ok(Some(rec))
}

fn finish_own_log(
    mut rec: OwnLog,
    end: &dart_framework::exec::RunEnd,
    a: &NodeArgs,
    plan: &Plan,
    w: usize,
) -> Result<(), Error> {
    let path = a.shape.each_log(&plan.processes[w]).unwrap_or_default();
    rec.finish(end)
        .map_err(|e| Error::Run(format!("--record-each {}: {e}", path.display())))?;
    Ok(())
}
