//! `dart launch GRAPH`: one OS process per placement of the graph (`dart node GRAPH
//! --process NAME`), coordinated and supervised by this one (docs/multiprocess.md).

use super::node::RunShape;
use clap::Args;
use dart::{Error, Exit};
use dart_framework::exec::ipc::{
    self, Coordinator, Domain, Down, Event, ExitReport, IpcError, Plan, Up, create_any,
    create_services, shm_free,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Set by Ctrl-C / SIGTERM.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// How long the launcher waits for every node's `Ready`.
const READY_TIMEOUT: Duration = Duration::from_secs(120);
/// How often the launcher looks at the nodes' progress when nothing happens.
const POLL: Duration = Duration::from_millis(200);

#[derive(Args)]
pub struct LaunchArgs {
    #[command(flatten)]
    pub shape: RunShape,
    /// The iceoryx2 domain of the run: the prefix of every file it creates in /dev/shm
    /// and /tmp/iceoryx2 (letters, digits, `-`, `.`, ending in `_`). Default:
    /// $DART_IPC_PREFIX, else a fresh one. A domain a live process uses is refused.
    #[arg(long, value_name = "PREFIX")]
    pub domain: Option<String>,
    /// A process that makes no progress (lockstep; default 10 s) or sends no heartbeat
    /// (real time; default 1 s) for this long is hung (stopped, looping, far too slow):
    /// lockstep ends the run, real time kills it and lets the others fail safe.
    #[arg(long, value_name = "SECONDS")]
    pub hang_timeout: Option<f64>,
}

/// Why a run failed, with the exit status that says so.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn error(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            message: message.into(),
        }
    }
}

impl From<Failure> for Error {
    fn from(f: Failure) -> Self {
        match f.code {
            EXIT_HUNG => Error::Hung(f.message),
            EXIT_DIED => Error::Run(f.message),
            _ => Error::Input(f.message),
        }
    }
}

impl From<IpcError> for Failure {
    fn from(e: IpcError) -> Self {
        Self::error(e.to_string())
    }
}

/// Exit status of a run during which a process died or failed (dart::error's table).
const EXIT_DIED: u8 = dart::error::RUN_FAILED;
/// Exit status of a run during which a process hung (dart::error's table).
const EXIT_HUNG: u8 = dart::error::PROCESS_HUNG;

pub fn launch(a: LaunchArgs) -> Result<Exit, Error> {
    let hang = a
        .hang_timeout
        .unwrap_or(if a.shape.lockstep { 10.0 } else { 1.0 });
    if !(hang.is_finite() && hang > 0.0 && hang <= 3600.0) {
        return Err(format!(
            "--hang-timeout {hang} must be a positive number of seconds (at most 3600)"
        )
        .into());
    }
    let hang = Duration::from_secs_f64(hang);
    let (graph, plan, end) = a.shape.load()?;
    let prefix = a
        .domain
        .clone()
        .or_else(|| std::env::var(ipc::PREFIX_ENV).ok())
        .unwrap_or_else(Domain::fresh_prefix);
    if let Some(path) = &a.shape.record {
        // the recorder process creates the log: a path it cannot create fails here
        dart_framework::files::check_seekable_output(std::path::Path::new(path))
            .map_err(|e| Error::Input(format!("--record {path}: {e}")))?;
    }
    let domain = Domain::create(&prefix).map_err(Error::input)?;
    // Ctrl-C / SIGTERM: the launcher ends the run (the nodes ignore SIGINT, which a
    // terminal sends to the whole process group)
    if let Err(e) = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::Relaxed)) {
        eprintln!("warning: cannot install the Ctrl-C handler: {e}");
    }
    let r = supervise(&a, &graph, &plan, end, &domain, hang);
    // every node has ended (stopped, killed or reaped): nothing of the run may be left
    let fin = domain.finish();
    let left = domain.leftovers();
    match r {
        Ok(()) => {
            fin.map_err(Error::run)?;
            if !left.is_empty() {
                return Err(Error::Run(format!(
                    "files of the run left behind: {left:?}"
                )));
            }
            Ok(Exit::Ok)
        }
        Err(f) => {
            if let Err(e) = fin {
                eprintln!("warning: clean-up of domain `{prefix}`: {e}");
            }
            Err(f.into())
        }
    }
}

fn supervise(
    a: &LaunchArgs,
    graph: &dart_framework::Graph,
    plan: &Plan,
    end: dart_framework::Tick,
    domain: &Domain,
    hang: Duration,
) -> Result<(), Failure> {
    let n = plan.processes.len();
    let mut co = Coordinator::create(domain, plan.hash, n)?;
    // every data wire exists before any node runs (a node opens, never creates)
    let mut wires = Vec::new();
    let mut progress = Vec::new();
    if a.shape.lockstep {
        for ch in plan.crossing() {
            let c = &plan.wiring.channels[ch];
            let name = iceoryx2_name(&plan.service(ch))?;
            let q = plan.lockstep_qos(ch);
            wires.push(create_any(c.msg, co.node(), &name, q)?);
        }
    } else {
        (wires, progress) = create_services(plan, co.node(), graph.time.base_hz)?;
    }
    check_shm(domain)?;
    let exe = std::env::current_exe()
        .map_err(|e| Failure::error(format!("cannot find the dart executable: {e}")))?;
    for name in &plan.processes {
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("node")
            .args(a.shape.to_args())
            .args(["--process", name])
            .stdin(std::process::Stdio::null());
        let i = co.spawn(&mut cmd)?;
        eprintln!("started process `{name}` (pid {})", co.workers()[i].pid());
    }
    co.wait_ready(READY_TIMEOUT)
        .map_err(|e| name_worker(e, plan))?;
    eprintln!(
        "{} processes ready: {}; shared memory {}",
        n,
        plan.processes.join(", "),
        domain.shm_usage()
    );
    if !a.shape.lockstep {
        let r = realtime(&mut co, plan, graph, hang);
        drop((wires, progress));
        return r;
    }
    let started = Instant::now();
    co.send(Down::Start { t0_ns: 0 })?;
    let mut done = vec![false; n];
    let mut last = vec![0u64; n];
    let mut moved = Instant::now();
    while !done.iter().all(|&d| d) {
        if INTERRUPTED.load(Ordering::Relaxed) {
            return Err(Failure {
                code: EXIT_DIED,
                message: "interrupted: the lockstep run is stopped (its log is not finished)"
                    .into(),
            });
        }
        match co.next(POLL)? {
            Event::Up(Up::Done { index, .. }) => done[index] = true,
            Event::Up(Up::Failed { index, reason }) => {
                return Err(Failure::error(format!(
                    "process `{}` failed: {reason}",
                    plan.processes[index]
                )));
            }
            Event::Up(_) => {}
            Event::Exited { index, pid, status } => {
                return Err(died(plan, index, pid, status, started));
            }
            Event::Timeout => {}
        }
        let mut any = false;
        for (i, l) in last.iter_mut().enumerate() {
            if let Some(p) = co.progress(i)?
                && p.done != *l
            {
                *l = p.done;
                any = true;
            }
        }
        if any {
            moved = Instant::now();
        } else if moved.elapsed() > hang {
            // the worker furthest behind can always advance: it is the one that hangs
            let i = (0..n)
                .filter(|&i| !done[i])
                .min_by_key(|&i| last[i])
                .unwrap_or(0);
            let pid = co.workers()[i].pid();
            return Err(Failure {
                code: EXIT_HUNG,
                message: format!(
                    "process `{}` (pid {pid}) made no progress for {:.1} s (at {:.3} s of the \
                     run): hung (stopped, looping) or far too slow; the run is stopped",
                    plan.processes[i],
                    hang.as_secs_f64(),
                    graph.time.seconds(last[i])
                ),
            });
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let mut digest = 0u64;
    let mut publications = 0u64;
    let mut stopped = None;
    for i in 0..n {
        if let Some(p) = co.progress(i)? {
            digest = digest.wrapping_add(p.digest);
            publications += p.publications;
            if let Some(s) = p.stop() {
                stopped = Some(s);
            }
        }
    }
    let ends = co.stop(Duration::from_secs(30))?;
    for (i, e) in ends.iter().enumerate() {
        if !e.success() {
            return Err(Failure::error(format!(
                "process `{}` {e} at the end of the run",
                plan.processes[i]
            )));
        }
    }
    let logical = graph.time.seconds(
        stopped
            .as_ref()
            .map_or(end, |s: &(u64, usize, String)| s.0 + 1),
    );
    match &stopped {
        Some((tick, _, reason)) => eprintln!(
            "stopped at {:.3} s ({reason}) after {wall:.3} s ({} real time) across {n} \
             processes; {publications} publications, digest {digest:016x}",
            graph.time.seconds(*tick),
            speed(logical, wall)
        ),
        None => eprintln!(
            "ran {logical:.3} s of logical time in {wall:.3} s ({} real time) across {n} \
             processes; {publications} publications, digest {digest:016x}",
            speed(logical, wall)
        ),
    }
    if let Some(path) = &a.shape.record {
        eprintln!("recorded to {path}");
    }
    drop((wires, progress));
    Ok(())
}

/// Logical seconds per wall second: `1234x`, `2.50x`.
fn speed(logical: f64, wall: f64) -> String {
    let x = logical / wall.max(1e-9);
    if x >= 10.0 {
        format!("{x:.0}x")
    } else {
        format!("{x:.2}x")
    }
}

/// Lead between the start message and tick 0: every node's threads start and open
/// their ports meanwhile (a loaded machine is slow at that).
const RT_LEAD: Duration = Duration::from_millis(1000);

/// The real-time run: one start time, heartbeats, stops relayed to every process, a
/// dead or hung process reported (a hung one killed) while the others go on and fail
/// safe through their stale inputs; the recorder flushed once everyone else has ended.
fn realtime(
    co: &mut Coordinator,
    plan: &Plan,
    graph: &dart_framework::Graph,
    hang: Duration,
) -> Result<(), Failure> {
    let n = plan.processes.len();
    let t0 = ipc::monotonic_ns() + RT_LEAD.as_nanos() as u64;
    let started = Instant::now() + RT_LEAD;
    co.send(Down::Start { t0_ns: t0 })?;
    let secs = |i: Instant| i.saturating_duration_since(started).as_secs_f64();
    let mut done = vec![false; n];
    let mut beat = vec![started; n];
    let mut verdicts: Vec<Option<(bool, String)>> = vec![None; n];
    // the first process that died or hung, and how
    let mut first_loss: Option<Failure> = None;
    let mut hung = vec![false; n];
    let mut stop: Option<dart_framework::Tick> = None;
    let mut flushed = false;
    let others_done = |done: &[bool]| (0..n).all(|i| done[i] || Some(i) == plan.recorder);
    let mut interrupted = false;
    while !done.iter().all(|&d| d) {
        if !interrupted && INTERRUPTED.load(Ordering::Relaxed) {
            // end every process at the next tick, as `dart run` ends on Ctrl-C
            interrupted = true;
            let ns = ipc::monotonic_ns().saturating_sub(t0);
            let tick = (u128::from(ns) * u128::from(graph.time.base_hz) / 1_000_000_000) as u64;
            if stop.is_none_or(|s| tick < s) {
                stop = Some(tick);
                eprintln!(
                    "interrupted at {:.3} s: ending every process",
                    graph.time.seconds(tick)
                );
                co.send(Down::EndAt {
                    tick: tick + 1,
                    reason: "interrupted".into(),
                })?;
            }
        }
        match co.next(Duration::from_millis(50))? {
            Event::Up(Up::Done {
                index,
                exact,
                summary,
                ..
            }) => {
                done[index] = true;
                verdicts[index] = Some((exact, summary));
            }
            Event::Up(Up::Heartbeat { index, .. }) => beat[index] = Instant::now(),
            Event::Up(Up::Stopped { tick, reason, .. }) => {
                if stop.is_none_or(|s| tick < s) {
                    stop = Some(tick);
                    eprintln!(
                        "stop requested at {:.3} s ({reason}): ending every process",
                        graph.time.seconds(tick)
                    );
                    co.send(Down::EndAt {
                        tick: tick + 1,
                        reason,
                    })?;
                }
            }
            Event::Up(Up::Failed { index, reason }) => {
                return Err(Failure::error(format!(
                    "process `{}` failed: {reason}",
                    plan.processes[index]
                )));
            }
            Event::Exited { index, pid, status } => {
                if done[index] {
                    continue;
                }
                done[index] = true;
                let (code, how) = if hung[index] {
                    (
                        EXIT_HUNG,
                        format!(
                            "hung (no heartbeat for {:.1} s) and was killed",
                            hang.as_secs_f64()
                        ),
                    )
                } else {
                    (EXIT_DIED, status.to_string())
                };
                let message = format!(
                    "process `{}` (pid {pid}) {how} {:.3} s after the start",
                    plan.processes[index],
                    secs(Instant::now())
                );
                eprintln!("{message}: the other processes go on, their inputs from it go stale");
                first_loss.get_or_insert(Failure { code, message });
                co.send(Down::Died { index })?;
            }
            Event::Timeout => {}
        }
        let now = Instant::now();
        for i in 0..n {
            if !done[i]
                && !hung[i]
                && now > started
                && now.duration_since(beat[i].max(started)) > hang
            {
                hung[i] = true;
                co.workers()[i].signal(libc::SIGKILL)?;
            }
        }
        if !flushed && others_done(&done) {
            if let Some(r) = plan.recorder
                && !done[r]
            {
                co.send(Down::Flush)?;
            }
            flushed = true;
        }
    }
    let ends = co.stop(Duration::from_secs(30))?;
    let (mut exact, mut reproducible) = (true, true);
    for (i, v) in verdicts.iter().enumerate() {
        if let Some((e, s)) = v {
            exact &= e;
            reproducible &= *e && (Some(i) == plan.recorder || s == "reproducible");
            eprintln!("process `{}`: {s}", plan.processes[i]);
        }
    }
    if let Some(f) = first_loss {
        return Err(f);
    }
    for (i, e) in ends.iter().enumerate() {
        if !e.success() {
            return Err(Failure::error(format!(
                "process `{}` {e} at the end of the run",
                plan.processes[i]
            )));
        }
    }
    eprintln!(
        "verdict: {}",
        match (reproducible, exact) {
            (true, _) =>
                "reproducible (every deadline met, every read as in lockstep, in every process)",
            (false, true) =>
                "outputs exact (deadlines were missed, but no read was affected: the outputs equal lockstep's)",
            (false, false) => "NOT REPRODUCIBLE (see the processes above)",
        }
    );
    Ok(())
}

/// Refuses a run whose shared memory does not fit in /dev/shm (iceoryx2's segments are
/// sparse: a too small /dev/shm fails in flight with SIGBUS, not at the start).
fn check_shm(domain: &Domain) -> Result<(), Failure> {
    let u = domain.shm_usage();
    let free = shm_free()?;
    let need = u.bytes.saturating_sub(u.allocated);
    if need > free {
        return Err(Failure::error(format!(
            "the run needs {:.1} MB more of /dev/shm, only {:.1} MB are free (containers: \
             --shm-size, or --ipc=host)",
            need as f64 / 1e6,
            free as f64 / 1e6
        )));
    }
    Ok(())
}

fn died(plan: &Plan, index: usize, pid: u32, status: ExitReport, started: Instant) -> Failure {
    Failure {
        code: EXIT_DIED,
        message: format!(
            "process `{}` (pid {pid}) {status} {:.3} s after the start: the run is stopped",
            plan.processes[index],
            started.elapsed().as_secs_f64()
        ),
    }
}

/// Names the process in an error about worker `i`.
fn name_worker(e: IpcError, plan: &Plan) -> Failure {
    match e {
        IpcError::ChildExited {
            index, pid, status, ..
        } => Failure {
            code: EXIT_DIED,
            message: format!(
                "process `{}` (pid {pid}) {status} before it was ready",
                plan.processes[index]
            ),
        },
        e => Failure::error(e.to_string()),
    }
}

fn iceoryx2_name(s: &str) -> Result<ipc::iceoryx2::prelude::ServiceName, Failure> {
    ipc::iceoryx2::prelude::ServiceName::new(s)
        .map_err(|e| Failure::error(format!("service name `{s}`: {e:?}")))
}
