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
//!
//! Files: this one builds the executor and runs it (threads, the observer loop);
//! `class.rs` is a class thread's loop and one block's release; `shared.rs` the state
//! the threads share and the handles onto it ([`StopHandle`], [`SourceHandle`]);
//! `report.rs` the figures of a run and their table; `rates.rs` the
//! `--displaySampleTime` printer.

mod class;
mod rates;
mod report;
mod shared;
mod sink;

pub use report::{BlockReport, RtReport, ThreadReport};
pub use shared::{SourceHandle, StopHandle};
pub use sink::SinkHandle;

use super::Observer;
use super::let_ring::{LetRing, ring_len};
use super::lockstep::{BuildError, build_block};
use super::spsc::SampleQueue;
use super::sys;
use super::wiring::Wiring;
use crate::graph::Graph;
use crate::time::Tick;
use class::{Class, RtNode, class_loop};
use rates::RatePrinter;
use shared::{Live, Producer, Shared};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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

/// A graph built for real-time execution.
pub struct RtExecutor {
    pub graph: Graph,
    classes: Vec<Class>,
    /// Nodes not stepped by a class thread: driver nodes (from the start) and sources
    /// taken over by [`RtExecutor::source`].
    fed: Vec<RtNode>,
    /// Per block: a [`SourceHandle`] / [`SinkHandle`] was handed out.
    taken: Vec<(bool, bool)>,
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
        let wiring = Wiring::new(&graph);
        let mut nodes = Vec::new();
        for (bi, b) in graph.blocks.iter().enumerate() {
            let (block, rng) = build_block(&graph, bi, seed)?;
            nodes.push(RtNode {
                index: bi,
                block,
                rng,
                period: b.period_ticks(&tb),
                deadline: b.deadline_ticks,
                rate_hz: b.rate_hz,
                k: 0,
                prev_release: None,
                inputs: wiring.inputs(bi).to_vec(),
                empty: b.spec.inputs.iter().map(|p| p.msg.new_slot()).collect(),
                outputs: wiring.outputs(bi).collect(),
                pending: b.spec.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                spare: b.spec.outputs.iter().map(|p| p.msg.new_slot()).collect(),
                stats: Default::default(),
                spec: b.spec,
                health: Default::default(),
            });
        }
        let max_period_s = graph
            .blocks
            .iter()
            .map(|b| 1.0 / f64::from(b.rate_hz))
            .fold(0.0, f64::max);
        let mut rings = Vec::new();
        let mut queues = Vec::new();
        for c in &wiring.channels {
            let n = &nodes[c.block];
            // the slowest reader of each wire sizes its ring
            let reader_deadline = c
                .readers
                .iter()
                .map(|r| nodes[r.block].deadline)
                .max()
                .unwrap_or(0);
            // a source may be fed by a driver publishing faster than the block's
            // declared rate: 4x margin for those
            let pb = &graph.blocks[c.block];
            let is_source = pb.spec.inputs.is_empty() || pb.driver.is_some();
            let period = if is_source {
                (n.period / 4).max(1)
            } else {
                n.period
            };
            let len = ring_len(period, n.deadline, reader_deadline);
            let msg = c.msg;
            rings.push(LetRing::new(len, || msg.new_slot()));
            let qlen = (f64::from(n.rate_hz) * 4.0 * (2.0 * max_period_s + 0.5)).ceil() as usize;
            queues.push(SampleQueue::new(qlen.clamp(64, 1 << 16), || msg.new_slot()));
        }
        let producers: Vec<Producer> = nodes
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
        // driver nodes are fed by their drivers (`driver::start`), never stepped
        let mut fed = Vec::new();
        for n in nodes {
            if graph.blocks[n.index].driver.is_some() {
                producers[n.index].fed.store(true, Ordering::Release);
                fed.push(n);
            } else if let Some(c) = classes.iter_mut().find(|c| c.rate_hz == n.rate_hz) {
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
            wiring,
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
        let taken = vec![(false, false); graph.blocks.len()];
        Ok(Self {
            graph,
            classes,
            fed,
            taken,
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

    /// Which output feeds which input (the channel numbering of every executor).
    pub fn wiring(&self) -> &Wiring {
        &self.shared.wiring
    }

    /// Channel index of output `block.port` (the same numbering as lockstep).
    pub fn channel(&self, name: &str) -> Option<usize> {
        self.shared.wiring.channel(name)
    }

    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.shared.clone())
    }

    /// Stops running block `name` and returns the handle through which a driver
    /// publishes its outputs instead. Only blocks without inputs (sources) and driver
    /// nodes (which no class thread runs) qualify; one handle per block.
    pub fn source(&mut self, name: &str) -> Result<SourceHandle, String> {
        let bi = self
            .graph
            .block(name)
            .ok_or_else(|| format!("no block `{name}`"))?;
        let is_driver = self.graph.blocks[bi].driver.is_some();
        if !is_driver && !self.graph.blocks[bi].spec.inputs.is_empty() {
            return Err(format!(
                "`{name}` has inputs: only source blocks can be fed by a driver"
            ));
        }
        if self.taken[bi].0 {
            return Err(format!("`{name}` is already fed by a driver"));
        }
        if !is_driver {
            let mut found = None;
            for c in &mut self.classes {
                if let Some(i) = c.nodes.iter().position(|n| n.index == bi) {
                    found = Some(c.nodes.remove(i));
                }
            }
            let node = found.ok_or_else(|| format!("`{name}` is already fed by a driver"))?;
            self.shared.producers[bi].fed.store(true, Ordering::Release);
            self.fed.push(node);
        }
        let node = self
            .fed
            .iter()
            .find(|n| n.index == bi)
            .ok_or_else(|| format!("`{name}` is not fed by a driver"))?;
        self.taken[bi].0 = true;
        Ok(SourceHandle {
            shared: self.shared.clone(),
            outputs: node.outputs.clone(),
            scratch: self.graph.blocks[bi]
                .spec
                .outputs
                .iter()
                .map(|p| p.msg.new_slot())
                .collect(),
            last: vec![None; node.outputs.len()],
        })
    }

    /// The handle through which the driver of driver node `name` reads the wires it
    /// drains to its device (its inputs); one per node.
    pub fn sink(&mut self, name: &str) -> Result<SinkHandle, String> {
        let bi = self
            .graph
            .block(name)
            .ok_or_else(|| format!("no block `{name}`"))?;
        if self.graph.blocks[bi].driver.is_none() {
            return Err(format!(
                "`{name}` is a block: only a driver node drains its inputs to a device"
            ));
        }
        if self.taken[bi].1 {
            return Err(format!("`{name}` already has a sink handle"));
        }
        self.taken[bi].1 = true;
        let inputs = self.shared.wiring.inputs(bi).to_vec();
        let n = inputs.len();
        Ok(SinkHandle {
            shared: self.shared.clone(),
            inputs,
            last: vec![None; n],
        })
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
            let mut disp = RatePrinter::new(s, meta.len());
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
