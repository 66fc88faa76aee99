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
    /// Real time: `kill:PROCESS@T` sends SIGKILL to the process T seconds after tick 0,
    /// `hang:PROCESS@T` SIGSTOP (it is then killed as hung); repeatable. An injected
    /// loss does not fail the run; what followed is reported (docs/faults.md).
    /// Start no process: wait for the nodes started by hand or by systemd units (`dart
    /// node GRAPH --process NAME --domain PREFIX`, same arguments), supervise them and
    /// start the run once every one is ready. Needs --domain.
    #[arg(long, requires = "domain")]
    pub attach: bool,
    #[arg(long = "fault", value_name = "KIND:PROCESS@T")]
    pub faults: Vec<ProcessFault>,
    /// Print a JSON summary on stdout (with --fault: per fault, when it was detected,
    /// what the stack did, the largest deviation and the outcome).
    #[arg(long)]
    pub json: bool,
    /// Hardware in the loop: the drone graph against `dart sim-server` at ADDR
    /// (host:port), its devices fed over UDP by one process (docs/hil.md); in lockstep
    /// with --lockstep, else in real time.
    #[arg(long, value_name = "ADDR", conflicts_with = "attach")]
    pub sim: Option<String>,
    /// With --sim: how long to wait for the simulator, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, requires = "sim")]
    pub sim_timeout: f64,
}

/// `--fault kill:PROCESS@T` or `hang:PROCESS@T` (issue 15's "process killed").
#[derive(Clone, Debug, PartialEq)]
pub struct ProcessFault {
    /// SIGSTOP (`hang`) instead of SIGKILL (`kill`).
    pub hang: bool,
    pub process: String,
    /// Seconds after tick 0.
    pub at: f64,
}

impl std::str::FromStr for ProcessFault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}`: expected kill:PROCESS@T or hang:PROCESS@T");
        let (kind, rest) = s.split_once(':').ok_or_else(bad)?;
        let hang = match kind {
            "kill" => false,
            "hang" => true,
            k => {
                return Err(format!(
                    "`{s}`: unknown process fault `{k}` (known: kill, hang)"
                ));
            }
        };
        let (process, at) = rest.split_once('@').ok_or_else(bad)?;
        if process.is_empty() {
            return Err(bad());
        }
        let at: f64 = at
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: `{at}` is not a number of seconds"))?;
        if !(at.is_finite() && (0.0..=1e6).contains(&at)) {
            return Err(format!("`{s}`: the time must be in [0, 1e6] s"));
        }
        Ok(Self {
            hang,
            process: process.to_string(),
            at,
        })
    }
}

impl ProcessFault {
    fn kind(&self) -> &'static str {
        if self.hang { "hang" } else { "kill" }
    }
}

/// What the launcher saw of one `--fault` (the log adds what the stack did).
#[derive(Clone, Debug, Default)]
struct FaultSeen {
    /// Seconds after tick 0 at which the signal was sent.
    injected_at: Option<f64>,
    /// When the launcher saw the loss, and how.
    detected_at: Option<f64>,
    detected_by: Option<String>,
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
    if let Some(addr) = &a.sim {
        super::hil_run::launch_for_sim(&a.shape, addr, a.sim_timeout)?;
    }
    let (graph, plan, end) = a.shape.load()?;
    check_faults(&a, &plan)?;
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
    if let Some(dir) = &a.shape.record_each {
        prepare_each_dir(dir, &plan)?;
    }
    let domain = Domain::create(&prefix).map_err(Error::input)?;
    // Ctrl-C / SIGTERM: the launcher ends the run (the nodes ignore SIGINT, which a
    // terminal sends to the whole process group)
    if let Err(e) = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::Relaxed)) {
        eprintln!("warning: cannot install the Ctrl-C handler: {e}");
    }
    let mut seen = vec![FaultSeen::default(); a.faults.len()];
    let r = supervise(&a, &graph, &plan, end, &domain, hang, &mut seen);
    // the losses the faults asked for are the run's purpose, not its failure
    let r = match r {
        Err(f) if !a.faults.is_empty() && (f.code == EXIT_DIED || f.code == EXIT_HUNG) => {
            let lost = |f: &Failure| {
                a.faults.iter().any(|x| {
                    f.message
                        .starts_with(&format!("process `{}` (pid", x.process))
                })
            };
            if lost(&f) { Ok(()) } else { Err(f) }
        }
        r => r,
    };
    if a.json {
        print_json(&a, &graph, &seen, r.as_ref().err());
    }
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
    seen: &mut [FaultSeen],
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
    if a.attach {
        attach(&mut co, a, plan, domain)?;
    } else {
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
    }
    eprintln!(
        "{} processes ready: {}; shared memory {}",
        n,
        plan.processes.join(", "),
        domain.shm_usage()
    );
    if !a.shape.lockstep {
        let r = realtime(&mut co, plan, graph, hang, &a.faults, seen);
        report_each(a, plan);
        drop((wires, progress));
        return r;
    }
    let started = Instant::now();
    co.send(Down::Start { t0_ns: 0 })?;
    super::hil_run::launch_started();
    let mut done = vec![false; n];
    let mut summaries = vec![String::new(); n];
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
            Event::Up(Up::Done { index, summary, .. }) => {
                done[index] = true;
                summaries[index] = summary;
            }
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
    for (name, s) in plan.processes.iter().zip(&summaries) {
        eprintln!("process `{name}`: {s}");
    }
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
    report_each(a, plan);
    drop((wires, progress));
    Ok(())
}

/// `--record-each DIR`: creates DIR; a process's log there must be creatable.
fn prepare_each_dir(dir: &str, plan: &Plan) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Input(format!("--record-each {dir}: {e}")))?;
    for p in &plan.processes {
        let path = std::path::Path::new(dir).join(format!("{p}.mcap"));
        dart_framework::files::check_seekable_output(&path)
            .map_err(|e| Error::Input(format!("--record-each {}: {e}", path.display())))?;
    }
    Ok(())
}

/// Says where `--record-each` wrote the logs and how to merge them.
fn report_each(a: &LaunchArgs, plan: &Plan) {
    if a.shape.record_each.is_some() {
        let files: Vec<String> = plan
            .processes
            .iter()
            .filter_map(|p| a.shape.each_log(p))
            .map(|p| p.display().to_string())
            .collect();
        eprintln!(
            "each process recorded its publications: {} (one log: dart log merge {} -o LOG)",
            files.join(", "),
            files.join(" ")
        );
    }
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
    faults: &[ProcessFault],
    seen: &mut [FaultSeen],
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
        inject(co, plan, faults, seen, started, &done)?;
        let wait = next_fault(faults, seen, started).map_or(Duration::from_millis(50), |d| {
            d.min(Duration::from_millis(50))
        });
        match co.next(wait)? {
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
                for (f, s) in faults.iter().zip(seen.iter_mut()) {
                    if plan.index(&f.process) == Some(index) && s.detected_at.is_none() {
                        s.detected_at = Some(secs(Instant::now()));
                        s.detected_by = Some(if hung[index] {
                            format!(
                                "launcher: no heartbeat for {:.1} s (hung), killed",
                                hang.as_secs_f64()
                            )
                        } else {
                            "launcher: the process's pidfd (it ended)".into()
                        });
                    }
                }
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

/// `--fault` needs real time and a process of the run, before its end.
fn check_faults(a: &LaunchArgs, plan: &Plan) -> Result<(), Error> {
    if a.faults.is_empty() {
        return Ok(());
    }
    if a.shape.lockstep {
        return Err(Error::Input(
            "--fault: a lockstep run cannot go on without a process (it stops, exit 4); \
             process faults are for real-time runs"
                .into(),
        ));
    }
    for f in &a.faults {
        if plan.index(&f.process).is_none() {
            return Err(Error::Input(format!(
                "--fault {}:{}@{}: the run has no process `{}`; its processes: {}",
                f.kind(),
                f.process,
                f.at,
                f.process,
                plan.processes.join(", ")
            )));
        }
        if f.at >= a.shape.duration {
            return Err(Error::Input(format!(
                "--fault {}:{}@{}: after the end of the run ({} s)",
                f.kind(),
                f.process,
                f.at,
                a.shape.duration
            )));
        }
    }
    Ok(())
}

/// Sends the signals of the faults that are due.
fn inject(
    co: &mut Coordinator,
    plan: &Plan,
    faults: &[ProcessFault],
    seen: &mut [FaultSeen],
    started: Instant,
    done: &[bool],
) -> Result<(), Failure> {
    let now = Instant::now();
    for (f, s) in faults.iter().zip(seen.iter_mut()) {
        if s.injected_at.is_some() || now < started + Duration::from_secs_f64(f.at) {
            continue;
        }
        let Some(i) = plan.index(&f.process) else {
            continue;
        };
        s.injected_at = Some(now.duration_since(started).as_secs_f64());
        if done[i] {
            continue;
        }
        let sig = if f.hang { libc::SIGSTOP } else { libc::SIGKILL };
        co.workers()[i].signal(sig)?;
        eprintln!(
            "fault: {} process `{}` (pid {}) at {:.3} s",
            if f.hang {
                "stopped (SIGSTOP)"
            } else {
                "killed (SIGKILL)"
            },
            f.process,
            co.workers()[i].pid(),
            s.injected_at.unwrap_or(0.0)
        );
    }
    Ok(())
}

/// How long until the next fault is due.
fn next_fault(faults: &[ProcessFault], seen: &[FaultSeen], started: Instant) -> Option<Duration> {
    faults
        .iter()
        .zip(seen)
        .filter(|(_, s)| s.injected_at.is_none())
        .map(|(f, _)| {
            (started + Duration::from_secs_f64(f.at)).saturating_duration_since(Instant::now())
        })
        .min()
}

/// What the stack did after the loss of `process` at `at` s, read from the run's log
/// (`--record`, written by the `log` process, which flies on).
#[derive(Default)]
struct Assessment {
    detected_at_s: Option<f64>,
    detected_by: Option<String>,
    actions: Vec<String>,
    max_deviation_cm: Option<f64>,
    outcome: String,
}

/// The publications of `topic`: (tick, value).
fn series<T: dart_framework::msg::Fields + Default>(
    log: &dart_framework::record::Log,
    topic: &str,
) -> Vec<(u64, T)> {
    log.messages
        .iter()
        .filter(|m| log.topics.get(m.topic).is_some_and(|t| t == topic))
        .filter_map(|m| {
            let mut v = T::default();
            dart_framework::msg::cdr::decode(&m.bytes, &mut v).ok()?;
            Some((m.tick, v))
        })
        .collect()
}

/// The safe behaviour of docs/multiprocess.md, looked for in the log: `nav` lost, the
/// mixer's failsafe (pilot, buzzer) after the last cyber-pilot frame; `sim` lost, the
/// controller's hold after the last T265 pose; `vision` lost, the planner's suspension
/// after the last detection; `log` lost, nothing (and no log to read).
fn assess(path: &str, process: &str, at: f64) -> Assessment {
    use dart_framework::msg::{AttitudeCommand, BodyState, GateTarget, MarkerDetections};
    use dart_framework::msg::{MixerStatus, Phase, Pose, RcChannels, Setpoint};
    let mut r = Assessment::default();
    let log = match dart_framework::record::Log::read_file(path) {
        Ok(l) => l,
        Err(e) => {
            r.outcome = format!("no log to assess ({e})");
            return r;
        }
    };
    let hz = log.base_hz as f64;
    let secs = |t: u64| t as f64 / hz;
    let from = (at * hz) as u64;
    // the largest distance between the truth and the set-point from the fault on
    let truth = series::<BodyState>(&log, "plant.state");
    let sp = series::<Setpoint>(&log, "planner.setpoint");
    let mut k = 0;
    let mut dev: Option<f64> = None;
    for (t, s) in &truth {
        while k + 1 < sp.len() && sp[k + 1].0 <= *t {
            k += 1;
        }
        if *t >= from
            && let Some((st, p)) = sp.get(k)
            && st <= t
        {
            let d = (s.p_fixed - p.p_fixed).norm() * 100.0;
            if d.is_finite() {
                dev = Some(dev.map_or(d, |m: f64| m.max(d)));
            }
        }
    }
    r.max_deviation_cm = dev;
    let after = |last: Option<u64>| last.map_or(from, |l| l.max(from));
    match process {
        "nav" => {
            let last = series::<RcChannels>(&log, "comm.rc").last().map(|x| x.0);
            let f = series::<MixerStatus>(&log, "mixer.status")
                .into_iter()
                .find(|(t, s)| *t > after(last) && s.failsafe && s.buzzer && !s.auto_active);
            if let Some((t, _)) = f {
                r.detected_at_s = Some(secs(t));
                r.detected_by = Some("mixer: no cyber-pilot frame for its timeout".into());
                r.actions.push("mixer failsafe (pilot, buzzer)".into());
            }
        }
        "sim" => {
            let last = series::<Pose>(&log, "t265.pose").last().map(|x| x.0);
            let moving = |c: &AttitudeCommand| c.roll != 0.0 || c.pitch != 0.0 || c.yaw_rate != 0.0;
            let f = series::<AttitudeCommand>(&log, "control.command")
                .into_iter()
                .find(|(t, c)| *t > after(last) && !moving(c));
            if let Some((t, _)) = f {
                r.detected_at_s = Some(secs(t));
                r.detected_by = Some("control: t265.pose stale".into());
                r.actions.push("hold (level, hover thrust)".into());
            }
        }
        "vision" => {
            let last = series::<MarkerDetections>(&log, "camera.markers")
                .last()
                .map(|x| x.0);
            let f = series::<GateTarget>(&log, "planner.target")
                .into_iter()
                .find(|(t, g)| *t > after(last) && g.phase == Phase::Off.code());
            if let Some((t, _)) = f {
                r.detected_at_s = Some(secs(t));
                r.detected_by = Some("planner: camera.markers stale".into());
                r.actions
                    .push("mission suspended (glide to the hover point)".into());
            }
        }
        _ => {}
    }
    r.outcome = match (process, r.actions.is_empty()) {
        ("log", _) => "the flight went on; the recording ended".into(),
        (_, false) => "failed safe".into(),
        (_, true) => "NO SAFE BEHAVIOUR SEEN in the log".into(),
    };
    r
}

/// `--json`: the run's end and, per `--fault`, what followed.
fn print_json(
    a: &LaunchArgs,
    graph: &dart_framework::Graph,
    seen: &[FaultSeen],
    failure: Option<&Failure>,
) {
    let _ = graph;
    let faults: Vec<serde_json::Value> = a
        .faults
        .iter()
        .zip(seen)
        .map(|(f, s)| {
            let log = a.shape.record.as_deref().filter(|_| f.process != "log");
            let x = match log {
                Some(p) => assess(p, &f.process, f.at),
                None => Assessment {
                    outcome: if f.process == "log" {
                        "the flight went on; the recording ended".into()
                    } else {
                        "not assessed (run with --record to read what the stack did)".into()
                    },
                    ..Assessment::default()
                },
            };
            serde_json::json!({
                "kind": format!("{}:{}", f.kind(), f.process),
                "process": f.process,
                "at_s": f.at,
                "expected": expected(&f.process),
                "injected_at_s": s.injected_at,
                "launcher_detected_at_s": s.detected_at,
                "launcher_detected_by": s.detected_by,
                "detected_at_s": x.detected_at_s,
                "detected_by": x.detected_by,
                "actions": x.actions,
                "max_deviation_cm": x.max_deviation_cm,
                "outcome": x.outcome,
            })
        })
        .collect();
    let v = serde_json::json!({
        "graph": a.shape.graph,
        "lockstep": a.shape.lockstep,
        "seed": a.shape.seed,
        "error": failure.map(|f| f.message.clone()),
        "faults": faults,
    });
    println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
}

/// The defined safe behaviour when `process` is lost (docs/multiprocess.md).
fn expected(process: &str) -> &'static str {
    match process {
        "nav" => {
            "the mixer hands the drone back to the pilot and sounds the buzzer within its timeout"
        }
        "sim" => "the controller holds (level, hover thrust) within two T265 periods",
        "vision" => "the planner suspends the mission within two camera periods",
        "log" => "the flight goes on; the recording is lost",
        _ => "its consumers see stale inputs and apply their safe behaviour",
    }
}

/// `--attach`: the services exist; tell the nodes (the open marker), and wait for every
/// one of them (the start barrier).
fn attach(
    co: &mut Coordinator,
    a: &LaunchArgs,
    plan: &Plan,
    domain: &Domain,
) -> Result<(), Failure> {
    ipc::mark_open(domain.prefix())?;
    eprintln!(
        "waiting for {} processes in domain `{}`: {} (each: dart node {} --process NAME \
         --domain {} and the same run options)",
        plan.processes.len(),
        domain.prefix(),
        plan.processes.join(", "),
        a.shape.graph,
        domain.prefix()
    );
    co.wait_attach(READY_TIMEOUT, |i, pid| {
        eprintln!("process `{}` (pid {pid}) joined", plan.processes[i]);
    })?;
    Ok(())
}
