//! `dart node GRAPH --process NAME`: one process of a multi-process run (started by
//! `dart launch`, or by hand / a systemd unit with the launcher's environment).

use clap::Args;
use dart::load::{duration_ticks, load_runnable, positive_seconds};
use dart::output::create_log;
use dart::{Error, Exit};
use dart_framework::exec::ipc::{
    self, IpcError, Plan, Up, Worker, run_realtime_recorder, run_realtime_worker, run_recorder,
    run_worker, wait_stop,
};
use dart_framework::exec::{RtConfig, Runtime};
use dart_framework::graph::Override;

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
    #[arg(long, value_name = "LOG")]
    pub record: Option<String>,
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
        a
    }

    /// The graph, its plan and the end tick.
    pub fn load(&self) -> Result<(dart_framework::Graph, Plan, dart_framework::Tick), Error> {
        positive_seconds("duration", self.duration)?;
        let graph = load_runnable(&self.graph, &self.params)?;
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
}

pub fn node(a: NodeArgs) -> Result<Exit, Error> {
    // a Ctrl-C at the terminal reaches the whole process group: the launcher ends the
    // run and tells every node when
    // SAFETY: setting a signal's disposition to SIG_IGN before any thread starts.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
    }
    let (graph, plan, end) = a.shape.load()?;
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
    let Some((index, workers)) = Worker::env_index() else {
        return Err(format!(
            "`dart node` runs one process of a run that `dart launch` coordinates: \
             start it with `dart launch {}` (the launcher sets {} and the worker index)",
            a.shape.graph,
            ipc::PREFIX_ENV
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
        return match run_realtime_worker(&plan, w, graph, a.shape.seed, cfg, end) {
            Ok(Some(e)) => {
                for line in e.report.summary().lines() {
                    eprintln!("{tag} {line}");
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
                summary: format!("{} windows, {} publications", we.windows, we.publications),
            })
            .map_err(ipc)?;
    } else {
        let rt = Runtime::new_placed(graph, a.shape.seed, |b| plan.block_process[b] == w)
            .map_err(Error::input)?;
        let Some(we) = run_worker(worker, plan, rt, end).map_err(ipc)? else {
            return Ok(());
        };
        worker
            .send(Up::Done {
                index: w,
                tick: we.done,
                exact: true,
                summary: format!("{} windows, {} publications", we.windows, we.publications),
            })
            .map_err(ipc)?;
    }
    wait_stop(worker).map_err(ipc)?;
    Ok(())
}
