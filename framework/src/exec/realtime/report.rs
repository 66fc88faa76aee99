//! What a real-time run reports: per block, per thread, the verdict, and the exit
//! summary table.

use super::RtExecutor;
use crate::block::BlockFault;
use crate::exec::lockstep::RunEnd;
use crate::exec::stats::Histogram;
use crate::exec::sys;
use crate::time::Tick;
use std::sync::atomic::Ordering;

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
    /// Samples from other processes lost before they were filed (a queue overflowed).
    pub link_lost: u64,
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
        self.deadline_misses() == 0 && self.outputs_exact()
    }

    /// Every read was the one lockstep makes (no LET violation, no dropped publication,
    /// no late driver sample): the outputs equal lockstep's even where a deadline was
    /// missed without a reader noticing. Weaker than [`RtReport::reproducible`], which
    /// also asks for every deadline met (a guarantee, not an observation).
    pub fn outputs_exact(&self) -> bool {
        self.let_violations == 0
            && self.ring_drops == 0
            && self.late_injections == 0
            && self.link_lost == 0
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
            s.push_str(&format!("NOT REPRODUCIBLE: {}\n", self.verdict_counts()));
        }
        s
    }
}

impl RtReport {
    /// The figures behind a "not reproducible" verdict, on one line.
    pub fn verdict_counts(&self) -> String {
        let mut s = format!(
            "{} deadline misses, {} LET violations{}, {} ring drops, {} late driver samples",
            self.deadline_misses(),
            self.let_violations,
            self.first_violation
                .map_or(String::new(), |t| format!(" (first at tick {t})")),
            self.ring_drops,
            self.late_injections
        );
        if self.link_lost > 0 {
            s.push_str(&format!(
                ", {} samples lost between processes",
                self.link_lost
            ));
        }
        s
    }
}

impl RtExecutor {
    /// The report of a finished run.
    pub(super) fn report(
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
            link_lost: s.link_lost.load(Ordering::Acquire),
            observed,
            warnings,
            wall_s,
            base_hz: s.base_hz,
        }
    }
}
