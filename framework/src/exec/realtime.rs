//! The real-time executor: rate-monotonic threads, wall-clock releases, the same LET
//! results as [`Runtime`](super::Runtime) (docs/realtime.md).
//!
//! * One thread per rate class; the blocks of a class run in graph order, one after the
//!   other. Higher rate = higher SCHED_FIFO priority (`priority`, `priority - 1`, ...,
//!   at least 1) where the process may, otherwise normal scheduling and a warning.
//! * Release `k` of a class is at `start + nanos(k * period)` on `CLOCK_MONOTONIC`,
//!   slept to with `clock_nanosleep(TIMER_ABSTIME)`: no drift, no busy-waiting.
//! * Wires are [`LetRing`]s: a release at `t` pins the latest sample stamped `<= t`; a
//!   producer's outputs are stamped `t + deadline`. Before reading, a release checks that
//!   every producer release whose publication is due `<= t` has completed (else a LET
//!   violation is counted: the run is not reproducible).
//! * Publications are queued (one [`SampleQueue`] per wire, never blocking) to the
//!   calling thread, which feeds them to the observer (recorder, tracker) in tick order.
//! * Per block: release jitter, execution time (fixed-size histograms), deadline misses.

use super::Observer;
use super::let_ring::{LetRing, Pick, Pinned, ring_len};
use super::lockstep::{BuildError, RunEnd, build_block};
use super::spsc::SampleQueue;
use super::stats::Histogram;
use super::sys;
use crate::block::{Block, BlockFault, BlockSpec, Context, Io, PortFault};
use crate::graph::Graph;
use crate::msg::{AnySlot, Health, Message, Slot};
use crate::registry::MAX_INPUTS;
use crate::time::Tick;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::sync::{Arc, Mutex};

/// How to run.
#[derive(Clone, Debug)]
pub struct RtConfig {
    /// SCHED_FIFO priority of the fastest class (the next ones get one less each, at
    /// least 1); `None`: normal scheduling.
    pub priority: Option<i32>,
    /// Lock all memory (`mlockall`) before starting.
    pub mlockall: bool,
    /// Pin every real-time thread to this CPU.
    pub cpu: Option<usize>,
    /// Print the active threads with expected and measured rates every second
    /// (`--displaySampleTime`, thesis 5.10).
    pub display: bool,
    /// Delay between `run` and tick 0 (threads get ready), seconds.
    pub lead_s: f64,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            priority: Some(50),
            mlockall: false,
            cpu: None,
            display: false,
            lead_s: 0.05,
        }
    }
}

/// A block ready to run in a class thread.
struct RtNode {
    index: usize,
    block: Box<dyn Block>,
    rng: ChaCha8Rng,
    period: Tick,
    deadline: Tick,
    rate_hz: u32,
    k: u64,
    prev_release: Option<Tick>,
    inputs: Vec<Option<usize>>,
    /// A never-published slot per input (what a release sees before any publication).
    empty: Vec<Box<dyn AnySlot>>,
    outputs: Vec<usize>,
    pending: Vec<Box<dyn AnySlot>>,
    /// The lockstep executor swaps pending and published slots; a second pending slot
    /// per output reproduces that exactly for blocks that write outputs in place.
    spare: Vec<Box<dyn AnySlot>>,
    stats: BlockStats,
    spec: BlockSpec,
    health: Health,
}

#[derive(Default)]
struct BlockStats {
    releases: u64,
    jitter: Histogram,
    exec: Histogram,
    misses: u64,
    first_miss: Option<Tick>,
}

struct Class {
    rate_hz: u32,
    period: Tick,
    nodes: Vec<RtNode>,
}

/// Per producer block: its schedule and how many releases have completed.
struct Producer {
    period: Tick,
    deadline: Tick,
    completed: AtomicU64,
    /// Fed by a driver through a [`SourceHandle`]: no schedule to check.
    fed: AtomicBool,
}

/// What the display and the recorder see of a class thread while it runs.
#[derive(Default)]
struct Live {
    /// Every release of this class with a tick below this one has completed.
    done_next: AtomicU64,
    releases: AtomicU64,
    misses: AtomicU64,
    max_jitter_ns: AtomicU64,
}

struct Shared {
    base_hz: u64,
    /// CLOCK_MONOTONIC ns of tick 0 (0 before `run`).
    start_ns: AtomicU64,
    rings: Vec<LetRing>,
    queues: Vec<SampleQueue>,
    /// Publications are queued for the observer.
    observed: AtomicBool,
    producers: Vec<Producer>,
    channel_block: Vec<usize>,
    /// Releases at ticks >= end do not happen.
    end: AtomicU64,
    /// The smallest tick at which a block requested a stop (u64::MAX: none).
    stop: AtomicU64,
    stop_reason: Mutex<Option<(Tick, String)>>,
    /// The earliest port fault: (block index, tick, fault); it also stops the run.
    fault: Mutex<Option<(usize, Tick, PortFault)>>,
    interrupted: AtomicBool,
    /// The run is over: drivers' samples are refused.
    finished: AtomicBool,
    live: Vec<Live>,
    let_violations: AtomicU64,
    late_injections: AtomicU64,
    first_violation: AtomicU64,
}

impl Shared {
    fn nanos(&self, tick: Tick) -> u64 {
        (u128::from(tick) * 1_000_000_000 / u128::from(self.base_hz)) as u64
    }
    /// The tick of the current wall time, rounded down (0 before the start).
    fn now_tick(&self) -> Tick {
        let start = self.start_ns.load(Ordering::Acquire);
        let el = sys::now_ns().saturating_sub(start);
        (u128::from(el) * u128::from(self.base_hz) / 1_000_000_000) as Tick
    }
    fn violation(&self, tick: Tick) {
        if tick <= self.stop.load(Ordering::Acquire) {
            self.let_violations.fetch_add(1, Ordering::Relaxed);
            self.first_violation.fetch_min(tick, Ordering::Relaxed);
        }
    }
}

/// Ends a run from another thread (Ctrl-C, SIGTERM, tests).
#[derive(Clone)]
pub struct StopHandle(Arc<Shared>);

impl StopHandle {
    /// Ends the run at the next tick: no release at or after it happens, and the
    /// publications up to the current tick are all recorded.
    pub fn interrupt(&self) {
        let s = &self.0;
        s.interrupted.store(true, Ordering::Release);
        let end = if s.start_ns.load(Ordering::Acquire) == 0 {
            0
        } else {
            s.now_tick() + 1
        };
        s.end.fetch_min(end, Ordering::AcqRel);
    }
}

/// A driver's handle on a source block: publishes samples on its outputs stamped with
/// the tick of their arrival (the first tick after the wall-clock time of the call).
/// `Send`, one per block: each output has exactly one writer.
pub struct SourceHandle {
    shared: Arc<Shared>,
    outputs: Vec<usize>,
    scratch: Vec<Box<dyn AnySlot>>,
    last: Vec<Option<Tick>>,
}

impl SourceHandle {
    /// Publishes `value` on output `port`; returns its stamp, or `None` when the run has
    /// not started or is over, or the port or type is wrong. Two samples of one port
    /// never share a tick: a second one within a tick is stamped one tick later.
    pub fn publish<T: Message>(&mut self, port: usize, value: T) -> Option<Tick> {
        let s = &*self.shared;
        let start = s.start_ns.load(Ordering::Acquire);
        if start == 0 || sys::now_ns() < start || s.finished.load(Ordering::Acquire) {
            return None;
        }
        let ch = *self.outputs.get(port)?;
        let scratch = self.scratch.get_mut(port)?;
        scratch.as_any_mut().downcast_mut::<Slot<T>>()?.value = value;
        let last = self.last.get_mut(port)?;
        let floor = last.map_or(0, |l| l + 1);
        let stamp = s.rings[ch].publish_with(&**scratch, || (s.now_tick() + 1).max(floor))?;
        *last = Some(stamp);
        // the stamp must be in memory before the wall clock reaches it: check afterwards
        fence(Ordering::SeqCst);
        if s.now_tick() >= stamp {
            s.late_injections.fetch_add(1, Ordering::Relaxed);
        }
        if s.observed.load(Ordering::Acquire) {
            s.queues[ch].push(stamp, &**scratch);
        }
        Some(stamp)
    }
}

/// Figures of one block after a run.
#[derive(Clone)]
pub struct BlockReport {
    pub name: String,
    pub rate_hz: u32,
    pub deadline_s: f64,
    pub releases: u64,
    /// Start of the block's step minus its ideal release time, ns.
    pub jitter: Histogram,
    /// Step execution time, ns.
    pub exec: Histogram,
    pub deadline_misses: u64,
    pub first_miss: Option<Tick>,
}

/// Figures of one class thread after a run.
#[derive(Clone)]
pub struct ThreadReport {
    pub rate_hz: u32,
    pub blocks: Vec<String>,
    pub priority: Option<i32>,
    pub releases: u64,
    pub measured_hz: f64,
}

/// How a real-time run went.
pub struct RtReport {
    pub end: RunEnd,
    pub interrupted: bool,
    pub blocks: Vec<BlockReport>,
    pub threads: Vec<ThreadReport>,
    /// Releases that read a wire whose due publication was not there yet (or was
    /// already overwritten): their results may differ from lockstep.
    pub let_violations: u64,
    pub first_violation: Option<Tick>,
    /// Publications dropped because a late reader still pinned the oldest ring slot.
    pub ring_drops: u64,
    /// Driver samples stamped with a tick the wall clock had reached before the sample
    /// was in memory (a release at that tick may have missed it).
    pub late_injections: u64,
    /// Publications not recorded because a recorder queue was full.
    pub queue_lost: u64,
    /// Publications handed to the observer.
    pub observed: u64,
    pub warnings: Vec<String>,
    pub wall_s: f64,
    pub base_hz: u64,
}

impl RtReport {
    pub fn deadline_misses(&self) -> u64 {
        self.blocks.iter().map(|b| b.deadline_misses).sum()
    }

    /// Every deadline met, every read as lockstep would see it: a lockstep replay of the
    /// recorded sources reproduces every output bit for bit.
    pub fn reproducible(&self) -> bool {
        self.deadline_misses() == 0
            && self.let_violations == 0
            && self.ring_drops == 0
            && self.late_injections == 0
    }

    /// Every read was the one lockstep makes (no LET violation, no dropped publication,
    /// no late driver sample): the outputs equal lockstep's even where a deadline was
    /// missed without a reader noticing. Weaker than [`RtReport::reproducible`], which
    /// also asks for every deadline met (a guarantee, not an observation).
    pub fn outputs_exact(&self) -> bool {
        self.let_violations == 0 && self.ring_drops == 0 && self.late_injections == 0
    }

    /// The exit summary: one line per block, then the verdict.
    pub fn summary(&self) -> String {
        let us = |v: Option<u64>| v.map_or("-".to_string(), |v| format!("{:.1}", v as f64 / 1e3));
        let mut s = format!(
            "{:<20} {:>5} {:>8} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>6}\n",
            "block",
            "Hz",
            "releases",
            "jit p50",
            "jit p99",
            "jit max",
            "exec min",
            "mean",
            "p99",
            "max",
            "missed"
        );
        s.push_str(&format!(
            "{:<36} | {:^26} | {:^35} |\n",
            "", "release jitter (us)", "execution time (us)"
        ));
        for b in &self.blocks {
            s.push_str(&format!(
                "{:<20} {:>5} {:>8} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>6}\n",
                b.name,
                b.rate_hz,
                b.releases,
                us(b.jitter.quantile(0.5)),
                us(b.jitter.quantile(0.99)),
                us((b.jitter.count > 0).then_some(b.jitter.max)),
                us((b.exec.count > 0).then_some(b.exec.min)),
                us(b.exec.mean().map(|m| m as u64)),
                us(b.exec.quantile(0.99)),
                us((b.exec.count > 0).then_some(b.exec.max)),
                b.deadline_misses
            ));
        }
        for t in &self.threads {
            s.push_str(&format!(
                "thread {:>5} Hz ({}): {} releases, measured {:.2} Hz, {}\n",
                t.rate_hz,
                t.blocks.join(", "),
                t.releases,
                t.measured_hz,
                t.priority
                    .map_or("normal scheduling".to_string(), |p| format!(
                        "SCHED_FIFO {p}"
                    ))
            ));
        }
        for w in &self.warnings {
            s.push_str(&format!("warning: {w}\n"));
        }
        if self.queue_lost > 0 {
            s.push_str(&format!(
                "RECORDING INCOMPLETE: {} publications lost (recorder queue full)\n",
                self.queue_lost
            ));
        }
        if self.reproducible() {
            s.push_str("reproducible: every deadline met, every read as in lockstep\n");
        } else {
            if self.outputs_exact() {
                s.push_str(
                    "(no read was affected by the misses: this run's outputs equal lockstep's)\n",
                );
            }
            s.push_str(&format!(
                "NOT REPRODUCIBLE: {} deadline misses, {} LET violations{}, {} ring drops, {} late driver samples\n",
                self.deadline_misses(),
                self.let_violations,
                self.first_violation
                    .map_or(String::new(), |t| format!(" (first at tick {t})")),
                self.ring_drops,
                self.late_injections
            ));
        }
        s
    }
}

/// A graph built for real-time execution.
pub struct RtExecutor {
    pub graph: Graph,
    classes: Vec<Class>,
    fed: Vec<RtNode>,
    shared: Arc<Shared>,
    cfg: RtConfig,
    warnings: Vec<String>,
    fifo: bool,
}

impl RtExecutor {
    /// Builds every block (same seeds as lockstep) and the rings of every wire.
    pub fn new(graph: Graph, seed: u64, cfg: RtConfig) -> Result<Self, BuildError> {
        let err = |m: String| {
            BuildError(crate::graph::GraphError {
                loc: None,
                message: m,
            })
        };
        if let Some(p) = cfg.priority
            && !(1..=99).contains(&p)
        {
            return Err(err(format!("real-time priority {p} must be in 1..=99")));
        }
        if let Some(c) = cfg.cpu
            && !sys::cpu_allowed(c)
        {
            return Err(err(format!(
                "CPU {c} does not exist or is not allowed for this process"
            )));
        }
        if !(cfg.lead_s.is_finite() && (0.0..=10.0).contains(&cfg.lead_s)) {
            return Err(err("lead time must be 0..=10 s".into()));
        }
        let tb = graph.time;
        let mut nodes = Vec::new();
        let mut channel_block = Vec::new();
        for (bi, b) in graph.blocks.iter().enumerate() {
            let (block, rng) = build_block(&graph, bi, seed)?;
            let mut outputs = Vec::new();
            for _ in b.spec.outputs {
                outputs.push(channel_block.len());
                channel_block.push(bi);
            }
            nodes.push(RtNode {
                index: bi,
                block,
                rng,
                period: b.period_ticks(&tb),
                deadline: b.deadline_ticks,
                rate_hz: b.rate_hz,
                k: 0,
                prev_release: None,
                inputs: vec![None; b.spec.inputs.len()],
                empty: b.spec.inputs.iter().map(|p| p.msg.new_slot()).collect(),
                outputs,
                pending: b.spec.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                spare: b.spec.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                stats: BlockStats::default(),
                spec: b.spec,
                health: Health::default(),
            });
        }
        // the slowest reader of each wire sizes its ring
        let mut reader_deadline = vec![0; channel_block.len()];
        for w in &graph.wires {
            let ch = nodes[w.from].outputs[w.from_port];
            nodes[w.to].inputs[w.to_port] = Some(ch);
            reader_deadline[ch] = reader_deadline[ch].max(nodes[w.to].deadline);
        }
        let max_period_s = graph
            .blocks
            .iter()
            .map(|b| 1.0 / f64::from(b.rate_hz))
            .fold(0.0, f64::max);
        let mut rings = Vec::new();
        let mut queues = Vec::new();
        for (ch, &bi) in channel_block.iter().enumerate() {
            let n = &nodes[bi];
            let port = ch - n.outputs[0];
            let msg = graph.blocks[bi].spec.outputs[port].msg;
            // a source may be fed by a driver publishing faster than the block's
            // declared rate: 4x margin for those
            let is_source = graph.blocks[bi].spec.inputs.is_empty();
            let period = if is_source {
                (n.period / 4).max(1)
            } else {
                n.period
            };
            let len = ring_len(period, n.deadline, reader_deadline[ch]);
            rings.push(LetRing::new(len, || msg.new_slot()));
            let qlen = (f64::from(n.rate_hz) * 4.0 * (2.0 * max_period_s + 0.5)).ceil() as usize;
            queues.push(SampleQueue::new(qlen.clamp(64, 1 << 16), || msg.new_slot()));
        }
        let producers = nodes
            .iter()
            .map(|n| Producer {
                period: n.period,
                deadline: n.deadline,
                completed: AtomicU64::new(0),
                fed: AtomicBool::new(false),
            })
            .collect();
        let mut rates: Vec<u32> = nodes.iter().map(|n| n.rate_hz).collect();
        rates.sort_unstable_by(|a, b| b.cmp(a));
        rates.dedup();
        let mut classes: Vec<Class> = rates
            .iter()
            .map(|&r| Class {
                rate_hz: r,
                period: tb.period_ticks(r),
                nodes: Vec::new(),
            })
            .collect();
        for n in nodes {
            if let Some(c) = classes.iter_mut().find(|c| c.rate_hz == n.rate_hz) {
                c.nodes.push(n);
            }
        }
        let mut warnings = Vec::new();
        let fifo = match cfg.priority {
            None => false,
            Some(_) => match sys::fifo_permitted() {
                Ok(()) => true,
                Err(e) => {
                    warnings.push(format!(
                        "SCHED_FIFO is not permitted ({e}; needs root or CAP_SYS_NICE): \
                         running with normal scheduling, expect larger jitter and missed deadlines"
                    ));
                    false
                }
            },
        };
        let shared = Arc::new(Shared {
            base_hz: tb.base_hz,
            start_ns: AtomicU64::new(0),
            rings,
            queues,
            observed: AtomicBool::new(false),
            producers,
            channel_block,
            end: AtomicU64::new(u64::MAX),
            stop: AtomicU64::new(u64::MAX),
            stop_reason: Mutex::new(None),
            fault: Mutex::new(None),
            interrupted: AtomicBool::new(false),
            finished: AtomicBool::new(false),
            live: (0..classes.len()).map(|_| Live::default()).collect(),
            let_violations: AtomicU64::new(0),
            late_injections: AtomicU64::new(0),
            first_violation: AtomicU64::new(u64::MAX),
        });
        Ok(Self {
            graph,
            classes,
            fed: Vec::new(),
            shared,
            cfg,
            warnings,
            fifo,
        })
    }

    /// Warnings found while building (e.g. no SCHED_FIFO): print them before running.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Channel index of output `block.port` (the same numbering as lockstep).
    pub fn channel(&self, name: &str) -> Option<usize> {
        let (b, p) = name.split_once('.')?;
        let bi = self.graph.block(b)?;
        let (pi, _) = self.graph.blocks[bi].spec.output(p)?;
        let before: usize = self.graph.blocks[..bi]
            .iter()
            .map(|b| b.spec.outputs.len())
            .sum();
        Some(before + pi)
    }

    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.shared.clone())
    }

    /// Stops running block `name` and returns the handle through which a driver
    /// publishes its outputs instead. Only blocks without inputs (sources) qualify.
    pub fn source(&mut self, name: &str) -> Result<SourceHandle, String> {
        let bi = self
            .graph
            .block(name)
            .ok_or_else(|| format!("no block `{name}`"))?;
        if !self.graph.blocks[bi].spec.inputs.is_empty() {
            return Err(format!(
                "`{name}` has inputs: only source blocks can be fed by a driver"
            ));
        }
        let mut found = None;
        for c in &mut self.classes {
            if let Some(i) = c.nodes.iter().position(|n| n.index == bi) {
                found = Some(c.nodes.remove(i));
            }
        }
        let node = found.ok_or_else(|| format!("`{name}` is already fed by a driver"))?;
        self.shared.producers[bi].fed.store(true, Ordering::Release);
        let h = SourceHandle {
            shared: self.shared.clone(),
            outputs: node.outputs.clone(),
            scratch: self.graph.blocks[bi]
                .spec
                .outputs
                .iter()
                .map(|p| p.msg.new_slot())
                .collect(),
            last: vec![None; node.outputs.len()],
        };
        self.fed.push(node);
        Ok(h)
    }

    /// Runs in real time until tick `end` (exclusive), a block's stop request or
    /// [`StopHandle::interrupt`]. Every publication is handed to `obs`, in tick order,
    /// on the calling thread (which never runs at real-time priority). Runs once.
    pub fn run(&mut self, end: Tick, mut obs: Option<&mut dyn Observer>) -> RtReport {
        let shared = self.shared.clone();
        let s = &*shared;
        s.end.fetch_min(end, Ordering::AcqRel);
        s.observed.store(obs.is_some(), Ordering::Release);
        let mut warnings = self.warnings.clone();
        if self.cfg.mlockall
            && let Err(e) = sys::lock_memory()
        {
            warnings.push(format!("mlockall failed: {e}"));
        }
        self.classes.retain(|c| !c.nodes.is_empty());
        let prios: Vec<Option<i32>> = (0..self.classes.len())
            .map(|i| {
                self.cfg
                    .priority
                    .filter(|_| self.fifo)
                    .map(|p| (p - i as i32).max(1))
            })
            .collect();
        let live: Vec<&Live> = (0..self.classes.len()).map(|i| &s.live[i]).collect();
        let any_fed = !self.fed.is_empty();
        let start = sys::now_ns() + (self.cfg.lead_s * 1e9) as u64;
        s.start_ns.store(start.max(1), Ordering::Release);
        let cpu = self.cfg.cpu;
        let meta = self.classes_meta();
        let thread_warnings = Mutex::new(Vec::new());
        let mut observed = 0u64;
        std::thread::scope(|scope| {
            let mut handles = Vec::new();
            for (ci, class) in self.classes.iter_mut().enumerate() {
                let prio = prios[ci];
                let live = live[ci];
                let tw = &thread_warnings;
                let h = std::thread::Builder::new()
                    .name(format!("dart-rt-{}hz", class.rate_hz))
                    .spawn_scoped(scope, move || {
                        if let Some(p) = prio
                            && let Err(e) = sys::set_fifo(p)
                        {
                            push_warning(
                                tw,
                                format!("{} Hz thread: SCHED_FIFO {p}: {e}", class.rate_hz),
                            );
                        }
                        if let Some(c) = cpu
                            && let Err(e) = sys::pin_to_cpu(c)
                        {
                            push_warning(tw, format!("{} Hz thread: CPU {c}: {e}", class.rate_hz));
                        }
                        class_loop(s, class, live);
                    });
                match h {
                    Ok(h) => handles.push(h),
                    Err(e) => {
                        push_warning(&thread_warnings, format!("cannot spawn a thread: {e}"));
                        s.end.store(0, Ordering::Release);
                    }
                }
            }
            // the recorder / display loop, at normal priority
            let mut disp = Display::new(s, meta.len());
            let feed_lag = s.base_hz / 100; // 10 ms of slack for driver stamps
            loop {
                let finished = handles.iter().all(|h| h.is_finished());
                let mut horizon = live
                    .iter()
                    .map(|l| l.done_next.load(Ordering::Acquire))
                    .min()
                    .unwrap_or(u64::MAX);
                if any_fed {
                    horizon = horizon.min(s.now_tick().saturating_sub(feed_lag));
                }
                if finished {
                    break;
                }
                let limit = limit_of(s);
                if let Some(o) = obs.as_deref_mut() {
                    observed += drain(s, o, horizon.min(limit.saturating_sub(1)));
                }
                if self.cfg.display {
                    disp.tick(s, &meta);
                }
                std::thread::sleep(std::time::Duration::from_millis(if obs.is_some() {
                    2
                } else {
                    20
                }));
            }
            for h in handles {
                if h.join().is_err() {
                    push_warning(&thread_warnings, "a real-time thread panicked".into());
                }
            }
        });
        let limit = limit_of(s);
        if let Some(o) = obs {
            // publications of a tick the lockstep run would not reach are not recorded
            if let Some(l) = limit.checked_sub(1) {
                if any_fed {
                    // drivers may still be publishing: wait for their stamps to pass
                    while s.now_tick() < l.saturating_add(s.base_hz / 100) && l < u64::MAX / 2 {
                        std::thread::sleep(std::time::Duration::from_millis(5));
                    }
                }
                observed += drain(s, o, l);
            }
        }
        s.finished.store(true, Ordering::Release);
        warnings.extend(thread_warnings.into_inner().unwrap_or_default());
        self.report(limit, warnings, observed, prios)
    }

    fn classes_meta(&self) -> Vec<(u32, String)> {
        self.classes
            .iter()
            .map(|c| {
                (
                    c.rate_hz,
                    c.nodes
                        .iter()
                        .map(|n| self.graph.blocks[n.index].name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            })
            .collect()
    }

    fn report(
        &self,
        limit: Tick,
        warnings: Vec<String>,
        observed: u64,
        prios: Vec<Option<i32>>,
    ) -> RtReport {
        let s = &*self.shared;
        let stop = s.stop.load(Ordering::Acquire);
        let reason = s.stop_reason.lock().ok().and_then(|g| g.clone());
        let interrupted = s.interrupted.load(Ordering::Acquire);
        let fault = s.fault.lock().ok().and_then(|g| *g);
        let end = if let Some((bi, tick, fault)) = fault {
            let b = &self.graph.blocks[bi];
            RunEnd::Fault(BlockFault {
                tick,
                block: b.name.clone(),
                kind: b.spec.kind,
                fault,
            })
        } else if stop != u64::MAX {
            RunEnd::Stopped {
                tick: stop,
                reason: reason.map_or_else(|| "stop".into(), |r| r.1),
            }
        } else if interrupted {
            RunEnd::Stopped {
                tick: limit.saturating_sub(1),
                reason: "interrupted".into(),
            }
        } else {
            RunEnd::Duration { tick: limit }
        };
        let start = s.start_ns.load(Ordering::Acquire);
        let wall_s = sys::now_ns().saturating_sub(start) as f64 / 1e9;
        let mut blocks: Vec<BlockReport> = self
            .classes
            .iter()
            .flat_map(|c| c.nodes.iter())
            .chain(self.fed.iter())
            .map(|n| {
                let b = &self.graph.blocks[n.index];
                BlockReport {
                    name: b.name.clone(),
                    rate_hz: b.rate_hz,
                    deadline_s: n.deadline as f64 / s.base_hz as f64,
                    releases: n.stats.releases,
                    jitter: n.stats.jitter.clone(),
                    exec: n.stats.exec.clone(),
                    deadline_misses: n.stats.misses,
                    first_miss: n.stats.first_miss,
                }
            })
            .collect();
        blocks.sort_by_key(|b| self.graph.block(&b.name));
        let threads = self
            .classes
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let rel = s.live[i].releases.load(Ordering::Acquire);
                ThreadReport {
                    rate_hz: c.rate_hz,
                    blocks: c
                        .nodes
                        .iter()
                        .map(|n| self.graph.blocks[n.index].name.clone())
                        .collect(),
                    priority: prios.get(i).copied().flatten(),
                    releases: rel,
                    measured_hz: if wall_s > 0.0 {
                        rel as f64 / wall_s
                    } else {
                        0.0
                    },
                }
            })
            .collect();
        let fv = s.first_violation.load(Ordering::Acquire);
        RtReport {
            end,
            interrupted,
            blocks,
            threads,
            let_violations: s.let_violations.load(Ordering::Acquire),
            first_violation: (fv != u64::MAX).then_some(fv),
            ring_drops: s
                .rings
                .iter()
                .map(|r| r.dropped.load(Ordering::Acquire))
                .sum(),
            late_injections: s.late_injections.load(Ordering::Acquire),
            queue_lost: s
                .queues
                .iter()
                .map(|q| q.lost.load(Ordering::Acquire))
                .sum(),
            observed,
            warnings,
            wall_s,
            base_hz: s.base_hz,
        }
    }
}

fn push_warning(w: &Mutex<Vec<String>>, m: String) {
    if let Ok(mut g) = w.lock() {
        g.push(m);
    }
}

/// Publications with a tick below this are the run's (lockstep's `run_until` limit).
fn limit_of(s: &Shared) -> Tick {
    let stop = s.stop.load(Ordering::Acquire);
    s.end.load(Ordering::Acquire).min(stop.saturating_add(1))
}

/// Hands every queued publication stamped `<= horizon` to `obs`, in tick order (ties:
/// channel order, as lockstep publishes). Returns how many.
fn drain(s: &Shared, obs: &mut dyn Observer, horizon: Tick) -> u64 {
    let mut n = 0;
    loop {
        let mut best: Option<(Tick, usize)> = None;
        for (ch, q) in s.queues.iter().enumerate() {
            if let Some(t) = q.front().and_then(|f| f.tick())
                && t <= horizon
                && best.is_none_or(|(bt, _)| t < bt)
            {
                best = Some((t, ch));
            }
        }
        let Some((t, ch)) = best else { return n };
        if let Some(f) = s.queues[ch].front() {
            obs.published(t, ch, f);
        }
        s.queues[ch].pop();
        n += 1;
    }
}

/// The periodic loop of one rate class.
fn class_loop(s: &Shared, class: &mut Class, live: &Live) {
    let start = s.start_ns.load(Ordering::Acquire);
    let mut k: u64 = 0;
    'run: loop {
        let t = k.saturating_mul(class.period);
        let ideal = start + s.nanos(t);
        // sleep to the absolute release time, in steps of at most 50 ms so that an
        // interrupt or a stop is seen soon even by slow classes
        loop {
            if t >= s.end.load(Ordering::Acquire) || t > s.stop.load(Ordering::Acquire) {
                break 'run;
            }
            let now = sys::now_ns();
            if now >= ideal {
                break;
            }
            sys::sleep_until_ns(ideal.min(now + 50_000_000));
        }
        let woke = sys::now_ns();
        live.max_jitter_ns
            .fetch_max(woke.saturating_sub(ideal), Ordering::Relaxed);
        for n in class.nodes.iter_mut() {
            release(s, n, t, ideal, start, live);
        }
        k += 1;
        live.done_next.store(t + class.period, Ordering::Release);
        live.releases.fetch_add(1, Ordering::Relaxed);
    }
    live.done_next.store(u64::MAX, Ordering::Release);
}

/// One release of one block at tick `t` (ideal wall time `ideal`).
fn release(s: &Shared, n: &mut RtNode, t: Tick, ideal: u64, start: u64, live: &Live) {
    let begin = sys::now_ns();
    let RtNode {
        index,
        block,
        rng,
        rate_hz,
        k,
        prev_release,
        inputs,
        empty,
        outputs,
        pending,
        spare,
        stats,
        deadline,
        spec,
        health,
        ..
    } = n;
    let mut stop_req: Option<String> = None;
    let mask;
    {
        // first pin every input (guards unpin when this scope ends, after the step)
        let mut pins: [Option<Pinned<'_>>; MAX_INPUTS] = [const { None }; MAX_INPUTS];
        let mut missing = [false; MAX_INPUTS];
        for (i, inp) in inputs.iter().enumerate().take(MAX_INPUTS) {
            let Some(ch) = *inp else { continue };
            let (Some(ring), Some(&pb)) = (s.rings.get(ch), s.channel_block.get(ch)) else {
                continue;
            };
            if let Some(p) = s.producers.get(pb)
                && !p.fed.load(Ordering::Relaxed)
                && t >= p.deadline
            {
                // the producer's latest release publishing at a tick <= t must be done
                let due = (t - p.deadline) / p.period.max(1) + 1;
                if p.completed.load(Ordering::Acquire) < due {
                    s.violation(t);
                }
            }
            match ring.pin(t) {
                Pick::Found(pin) => pins[i] = Some(pin),
                Pick::Nothing => missing[i] = true,
                Pick::Evicted => {
                    s.violation(t);
                    missing[i] = true;
                }
            }
        }
        let mut refs: [Option<&dyn AnySlot>; MAX_INPUTS] = [None; MAX_INPUTS];
        for (i, r) in refs.iter_mut().enumerate().take(inputs.len()) {
            *r = match &pins[i] {
                Some(p) => Some(p.slot()),
                None if missing[i] => empty.get(i).map(|e| &**e),
                None => None,
            };
        }
        let n_in = inputs.len().min(MAX_INPUTS);
        let mut io = Io::new(spec, &refs[..n_in], pending, *prev_release).with_health(health);
        let mut ctx = Context::new(t, *k, s.base_hz, *rate_hz, rng, &mut stop_req);
        block.step(&mut io, &mut ctx);
        mask = io.written_mask();
        if let Some(f) = io.fault() {
            if let Ok(mut g) = s.fault.lock()
                && g.is_none_or(|(_, gt, _)| t < gt)
            {
                *g = Some((*index, t, f));
            }
            stop_req.get_or_insert_with(|| "port fault".into());
        }
    }
    let stamp = t + *deadline;
    let observed = s.observed.load(Ordering::Relaxed);
    for (i, &ch) in outputs.iter().enumerate() {
        if i >= 64 || mask & (1 << i) == 0 {
            continue;
        }
        s.rings[ch].publish(stamp, &*pending[i]);
        if observed {
            s.queues[ch].push(stamp, &*pending[i]);
        }
        std::mem::swap(&mut pending[i], &mut spare[i]);
    }
    if let Some(p) = s.producers.get(*index) {
        p.completed.store(*k + 1, Ordering::Release);
    }
    if let Some(reason) = stop_req {
        s.stop.fetch_min(t, Ordering::AcqRel);
        if let Ok(mut g) = s.stop_reason.lock()
            && g.as_ref().is_none_or(|(gt, _)| t < *gt)
        {
            *g = Some((t, reason));
        }
    }
    let done = sys::now_ns();
    stats.releases += 1;
    stats.jitter.record(begin.saturating_sub(ideal));
    stats.exec.record(done.saturating_sub(begin));
    if done > start + s.nanos(stamp) {
        stats.misses += 1;
        stats.first_miss.get_or_insert(t);
        live.misses.fetch_add(1, Ordering::Relaxed);
    }
    *prev_release = Some(t);
    *k += 1;
}

/// `--displaySampleTime`: the active threads, expected and measured rates, once a second.
struct Display {
    last_ns: u64,
    last_releases: Vec<u64>,
}

impl Display {
    fn new(s: &Shared, classes: usize) -> Self {
        Self {
            last_ns: s.start_ns.load(Ordering::Acquire),
            last_releases: vec![0; classes],
        }
    }
    fn tick(&mut self, s: &Shared, meta: &[(u32, String)]) {
        let now = sys::now_ns();
        if now < self.last_ns + 1_000_000_000 {
            return;
        }
        let dt = (now - self.last_ns) as f64 / 1e9;
        let el = now.saturating_sub(s.start_ns.load(Ordering::Acquire)) as f64 / 1e9;
        let mut out = format!("[{el:7.1} s] active threads:\n");
        for (i, (rate, names)) in meta.iter().enumerate() {
            let l = &s.live[i];
            let r = l.releases.load(Ordering::Relaxed);
            // the first window also holds the release at tick 0: count intervals
            let prev = self
                .last_releases
                .get(i)
                .copied()
                .unwrap_or(0)
                .max(1)
                .min(r);
            let jit = l.max_jitter_ns.swap(0, Ordering::Relaxed);
            out.push_str(&format!(
                "  {rate:>5} Hz [{names}]: expected {:.2} Hz, measured {:.2} Hz, max jitter {:.1} us, deadline misses {}\n",
                f64::from(*rate),
                r.saturating_sub(prev) as f64 / dt,
                jit as f64 / 1e3,
                l.misses.load(Ordering::Relaxed)
            ));
            if let Some(p) = self.last_releases.get_mut(i) {
                *p = r;
            }
        }
        eprint!("{out}");
        self.last_ns = now;
    }
}
