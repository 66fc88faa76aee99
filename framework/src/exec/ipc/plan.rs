//! The plan of a multi-process run: which process runs which blocks, which channels
//! cross processes (and to whom), the services they use and their queue depths, and how
//! far each lockstep worker may run given what the others have done (docs/multiprocess.md
//! "The window protocol").
//!
//! Workers are numbered by [`Graph::processes`] (the order of their first block), the
//! recorder last. Everything here is a pure function of the graph, the seed and whether
//! the run records: the launcher and every worker compute the same plan.
//!
//! # Windows
//!
//! Lockstep worker `W` has run every release before `D_W` and sent their outputs. It may
//! run the releases of `[D_W, X)` when every sample they read is already sent. A wire
//! from block `b_p` of process `P` (period `p`, LET deadline `d`) into block `b_c` of `W`
//! (period `c`): the first release of `b_p` not yet run is `r* = ⌈D_P / p⌉ p`, its
//! sample becomes visible at `r* + d`, and the first release of `b_c` that can see it is
//! `c* = ⌈(r* + d) / c⌉ c`. Every release of `b_c` before `c*` reads only samples of
//! releases before `r*` (sent), so
//!
//! ```text
//! X_W = min( end, min over wires into W of c*(D_P), D_W + L, min over consumers C of W of D_C + L )
//! ```
//!
//! (research/iceoryx2.md §3's `T' = next_release_of_P(≥ T) + d`, refined by the
//! consumer's own releases: a 30 Hz camera reading a 1000 Hz plant synchronises at 30 Hz,
//! not 1000). The lead `L` bounds how far a worker runs ahead of its consumers, so that
//! every queue has a fixed depth (`Qos`); the worker with the smallest `D` can always
//! advance (its producers are at least as far, `c* > D_P ≥ D_W`; its consumers too,
//! `D_C + L > D_W`), so the run never deadlocks. The windows are a closed form of the
//! schedule, no table over the hyperperiod is needed.
//!
//! The recorder has published every tick before `D_rec`; since a publication of a
//! release `r` comes at `r + d > r`, every publication at a tick `≤ min_P D_P` is in its
//! queues: `X_rec = min_P D_P + 1`.

use super::wire::Qos;
use crate::exec::wiring::Wiring;
use crate::graph::Graph;
use crate::msg::fnv1a;
use crate::time::Tick;

/// The recorder's process name when the graph names none.
pub const DEFAULT_RECORDER: &str = "log";

/// The recorder's lead in units of [`Plan::lead`].
pub const RECORDER_LEAD: Tick = 8;

/// One channel as the plan sees it.
#[derive(Clone, Debug)]
pub struct ChannelPlan {
    /// The producer's process.
    pub producer: usize,
    /// The other processes that read it (the recorder included), ascending.
    pub remote: Vec<usize>,
}

/// Who runs what in a multi-process run.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Worker names by index.
    pub processes: Vec<String>,
    /// The recorder's index, when the run records.
    pub recorder: Option<usize>,
    /// Per block: its process.
    pub block_process: Vec<usize>,
    /// Per channel (the [`Wiring`] numbering).
    pub channels: Vec<ChannelPlan>,
    /// The run's hash: [`graph_hash`] and the worker names (a worker that places the
    /// recorder differently is another run). Names the data services; checked at Ready.
    pub hash: u64,
    /// How far (ticks) a lockstep worker may run ahead of its consumers.
    pub lead: Tick,
    /// How far (ticks) a lockstep worker may run ahead of the recorder, a pure sink:
    /// [`RECORDER_LEAD`] times `lead`, so that the producers never wait for the log.
    pub recorder_lead: Tick,
    /// The recorder runs windows that end on multiples of this (or at the end of the
    /// run): it wakes once per chunk, not on every producer window (`recorder_lead / 4`).
    pub recorder_chunk: Tick,
    pub wiring: Wiring,
    /// Per block: its period (ticks).
    periods: Vec<Tick>,
    /// Per worker: (producer process, producer period, deadline, consumer period) of
    /// every wire into it, deduplicated.
    constraints: Vec<Vec<(usize, Tick, Tick, Tick)>>,
}

/// The hash of a run: the merged graph text (every include, override and `--param`
/// applied) and the seed. Two processes that compute the same hash run the same graph.
pub fn graph_hash(graph: &Graph, seed: u64) -> u64 {
    let mut text = graph.text.clone().into_bytes();
    text.extend_from_slice(format!("\0seed={seed}").as_bytes());
    fnv1a(&text)
}

impl Plan {
    /// The plan of `graph` with `seed`; with `record`, the recorder process is added (the
    /// graph's `recorder:`, else [`DEFAULT_RECORDER`]).
    pub fn new(graph: &Graph, seed: u64, record: bool) -> Result<Self, String> {
        let mut processes: Vec<String> = graph.processes().iter().map(|s| s.to_string()).collect();
        let recorder = if record {
            let name = graph.recorder.as_deref().unwrap_or(DEFAULT_RECORDER);
            if processes.iter().any(|p| p == name) {
                return Err(format!(
                    "the recorder process `{name}` hosts blocks: name another one with \
                     `recorder: \"NAME\"` in the graph"
                ));
            }
            processes.push(name.to_string());
            Some(processes.len() - 1)
        } else {
            None
        };
        let index = |name: &str| processes.iter().position(|p| p == name).unwrap_or(0);
        let block_process: Vec<usize> = (0..graph.blocks.len())
            .map(|b| index(graph.process(b)))
            .collect();
        let wiring = Wiring::new(graph);
        let periods: Vec<Tick> = graph
            .blocks
            .iter()
            .map(|b| b.period_ticks(&graph.time))
            .collect();
        let mut channels = Vec::new();
        let mut constraints = vec![Vec::new(); processes.len()];
        for c in &wiring.channels {
            let producer = block_process[c.block];
            let mut remote: Vec<usize> = c
                .readers
                .iter()
                .map(|r| block_process[r.block])
                .filter(|&p| p != producer)
                .collect();
            for r in &c.readers {
                let w = block_process[r.block];
                if w != producer {
                    let k = (producer, c.period, c.deadline, periods[r.block]);
                    if !constraints[w].contains(&k) {
                        constraints[w].push(k);
                    }
                }
            }
            remote.extend(recorder);
            remote.sort_unstable();
            remote.dedup();
            channels.push(ChannelPlan { producer, remote });
        }
        let longest = periods.iter().copied().max().unwrap_or(1);
        let mut h = graph_hash(graph, seed).to_le_bytes().to_vec();
        h.extend_from_slice(processes.join("\0").as_bytes());
        let hash = fnv1a(&h);
        let lead = (2 * longest).max(graph.time.base_hz / 10).max(1);
        let recorder_lead = RECORDER_LEAD * lead;
        Ok(Self {
            processes,
            recorder,
            block_process,
            channels,
            hash,
            lead,
            recorder_lead,
            recorder_chunk: (recorder_lead / 4).max(1),
            wiring,
            periods,
            constraints,
        })
    }

    /// The index of process `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.processes.iter().position(|p| p == name)
    }

    /// The blocks of worker `w`.
    pub fn blocks_of(&self, w: usize) -> Vec<usize> {
        (0..self.block_process.len())
            .filter(|&b| self.block_process[b] == w)
            .collect()
    }

    /// The channels that cross processes (have remote readers), ascending.
    pub fn crossing(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.channels.len()).filter(|&c| !self.channels[c].remote.is_empty())
    }

    /// The channels worker `w` reads from other processes, ascending.
    pub fn inputs_of(&self, w: usize) -> Vec<usize> {
        self.crossing()
            .filter(|&c| self.channels[c].remote.contains(&w))
            .collect()
    }

    /// The channels worker `w` produces that other processes read, ascending.
    pub fn outputs_of(&self, w: usize) -> Vec<usize> {
        self.crossing()
            .filter(|&c| self.channels[c].producer == w)
            .collect()
    }

    /// The workers whose window may grow when `w` progresses: those reading `w`'s
    /// outputs and those whose outputs `w` reads (their lead is bounded by `w`).
    pub fn neighbours(&self, w: usize) -> Vec<usize> {
        let mut out = Vec::new();
        for c in self.crossing() {
            let ch = &self.channels[c];
            if ch.producer == w {
                out.extend(ch.remote.iter().copied());
            } else if ch.remote.contains(&w) {
                out.push(ch.producer);
            }
        }
        out.retain(|&o| o != w);
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The service name of channel `ch`.
    pub fn service(&self, ch: usize) -> String {
        format!("dart/{:016x}/{}", self.hash, self.wiring.channels[ch].name)
    }

    /// The service name of block `b`'s real-time progress.
    pub fn progress_service(&self, b: usize) -> String {
        let c = self.wiring.outputs(b).start;
        let name = self
            .wiring
            .channels
            .get(c)
            .map_or(String::new(), |c| c.name.clone());
        let block = name.split('.').next().unwrap_or_default();
        format!("dart/{:016x}/{block}/progress", self.hash)
    }

    /// The queue of channel `ch` in lockstep: a consumer drains it at the start of every
    /// window; between two drains its producer runs at most `lead` beyond the
    /// consumer's progress, which was at most `lead + d + p` behind the producer's
    /// releases at the previous drain: `(2 lead + d) / p + 3` samples. When the recorder
    /// reads it, its lead and chunk count instead: the producer runs at most
    /// `recorder_lead` beyond the recorder's progress, which was at most
    /// `recorder_lead + chunk + d + p` behind at the previous drain.
    pub fn lockstep_qos(&self, ch: usize) -> Qos {
        let c = &self.wiring.channels[ch];
        let p = c.period.max(1);
        let n = self.channels[ch].remote.len().max(1);
        let span = if self
            .recorder
            .is_some_and(|r| self.channels[ch].remote.contains(&r))
        {
            (2 * self.recorder_lead + self.recorder_chunk).max(2 * self.lead)
        } else {
            2 * self.lead
        };
        Qos {
            buffer: usize::try_from((span + c.deadline) / p + 3).unwrap_or(1 << 16),
            max_publishers: 1,
            max_subscribers: n,
            borrowed: 2,
            loaned: 2,
            history: 0,
            max_nodes: n + 2,
        }
    }

    /// The real-time consumer classes of channel `ch`: (process, period) of every
    /// reader in another process, deduplicated; the recorder as period `poll`.
    pub fn realtime_readers(&self, ch: usize, poll: Tick) -> Vec<(usize, Tick)> {
        let c = &self.wiring.channels[ch];
        let producer = self.channels[ch].producer;
        let mut out: Vec<(usize, Tick)> = c
            .readers
            .iter()
            .map(|r| (self.block_process[r.block], self.periods[r.block]))
            .filter(|&(w, _)| w != producer)
            .collect();
        if let Some(r) = self.recorder {
            out.push((r, poll));
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The queue of channel `ch` in real time: every consumer class thread polls it
    /// at each of its releases (the recorder every `poll` ticks), so between two polls
    /// its producer sends at most `⌈period / p⌉` samples, plus one stamped ahead of the
    /// reader (published before its tick), plus one.
    pub fn realtime_qos(&self, ch: usize, poll: Tick) -> Qos {
        let c = &self.wiring.channels[ch];
        let readers = self.realtime_readers(ch, poll);
        let periods: Vec<Tick> = readers.iter().map(|r| r.1).collect();
        let mut q = Qos::for_wire(c.period, &periods, 0);
        q.buffer += 1 + c.deadline.div_ceil(c.period.max(1)) as usize;
        q.max_subscribers = readers.len().max(1);
        q.max_nodes = readers.len() + 2;
        q
    }

    /// Whether block `b` publishes its real-time progress (it has an output another
    /// process reads).
    pub fn has_progress(&self, b: usize) -> bool {
        self.wiring
            .outputs(b)
            .any(|c| !self.channels[c].remote.is_empty())
    }

    /// The queue of block `b`'s real-time progress: read by every class that reads one
    /// of its outputs from another process (and the recorder, every `poll` ticks); only
    /// the latest matters.
    pub fn progress_qos(&self, b: usize, poll: Tick) -> Qos {
        let mut readers: Vec<(usize, Tick)> = self
            .wiring
            .outputs(b)
            .flat_map(|c| self.realtime_readers(c, poll))
            .collect();
        readers.sort_unstable();
        readers.dedup();
        let periods: Vec<Tick> = readers.iter().map(|r| r.1).collect();
        let mut q = Qos::for_wire(self.periods[b], &periods, 0);
        q.max_subscribers = readers.len().max(1);
        q.max_nodes = readers.len() + 2;
        q
    }

    /// How far lockstep worker `w` may run: releases before the returned tick (see the
    /// module doc). `done[i]` is worker i's progress, `end` the end of the run.
    pub fn limit(&self, w: usize, done: &[Tick], end: Tick) -> Tick {
        if Some(w) == self.recorder {
            let others = (0..self.processes.len())
                .filter(|&i| i != w)
                .map(|i| done[i])
                .min()
                .unwrap_or(end);
            return others.saturating_add(1).min(end);
        }
        let mut x = end.min(done[w].saturating_add(self.lead));
        for &(p, period, d, c) in &self.constraints[w] {
            if done[p] >= end {
                continue; // finished: everything it will ever send is sent
            }
            let r = done[p].div_ceil(period) * period;
            x = x.min((r + d).div_ceil(c) * c);
        }
        for o in self.outputs_of(w) {
            for &cons in &self.channels[o].remote {
                let lead = if Some(cons) == self.recorder {
                    self.recorder_lead
                } else {
                    self.lead
                };
                x = x.min(done[cons].saturating_add(lead));
            }
        }
        x
    }

    /// Whether the recorder, having written every tick before `done`, should run a
    /// window up to `x` (its [`Plan::limit`]) now: once `x` reaches the next multiple
    /// of [`Plan::recorder_chunk`] after `done`, or the end of the run. A producer
    /// rings the recorder only when its progress crosses such a multiple
    /// ([`Plan::crosses_chunk`]), reports a stop or ends, so the recorder sleeps between.
    /// No deadlock: a producer waits for the recorder only when it is
    /// `recorder_lead >= chunk` ahead of it, and then every producer is past the
    /// recorder's next multiple.
    pub fn recorder_due(&self, done: Tick, x: Tick, end: Tick) -> bool {
        let next = (done / self.recorder_chunk + 1) * self.recorder_chunk;
        // x = min_P D_P + 1: due once every producer has run the releases before `next`
        x > done && (x > next || x >= end)
    }

    /// Whether a producer's progress from `from` to `to` crosses a multiple of the
    /// recorder's chunk (the recorder may have become due).
    pub fn crosses_chunk(&self, from: Tick, to: Tick) -> bool {
        from / self.recorder_chunk != to / self.recorder_chunk
    }

    /// The period of block `b`, ticks.
    pub fn period(&self, b: usize) -> Tick {
        self.periods[b]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan by hand: `procs` workers, wires (producer proc, period, deadline,
    /// consumer proc, consumer period).
    fn plan(procs: usize, wires: &[(usize, Tick, Tick, usize, Tick)], lead: Tick) -> Plan {
        let mut constraints = vec![Vec::new(); procs];
        for &(p, per, d, w, c) in wires {
            constraints[w].push((p, per, d, c));
        }
        Plan {
            processes: (0..procs).map(|i| format!("p{i}")).collect(),
            recorder: None,
            block_process: Vec::new(),
            channels: Vec::new(),
            hash: 0,
            lead,
            recorder_lead: RECORDER_LEAD * lead,
            recorder_chunk: (RECORDER_LEAD * lead / 4).max(1),
            wiring: Wiring::default(),
            periods: Vec::new(),
            constraints,
        }
    }

    #[test]
    fn the_window_is_the_largest_that_reads_only_sent_samples() {
        // brute force over small schedules: every consumer release c in [D_W, X) reads
        // only samples of producer releases before D_P (r + d <= c => r < D_P), and the
        // release at X (if X is not capped) would read one that is not sent
        for p in 1..7u64 {
            for d in 1..=p {
                for c in 1..7u64 {
                    let pl = plan(2, &[(0, p, d, 1, c)], 1000);
                    for dp in 0..30u64 {
                        for dw in 0..30u64 {
                            let x = pl.limit(1, &[dp, dw], 10_000);
                            let reads_unsent = |t: Tick| {
                                t.is_multiple_of(c)
                                    && (0..=t).any(|r| r.is_multiple_of(p) && r + d <= t && r >= dp)
                            };
                            for t in dw..x {
                                assert!(
                                    !reads_unsent(t),
                                    "p {p} d {d} c {c} D_P {dp} D_W {dw}: X {x}, release {t}"
                                );
                            }
                            assert!(
                                x <= dw || reads_unsent(x) || x == dw + 1000,
                                "p {p} d {d} c {c} D_P {dp}: X {x} is not the first unsafe release"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_30_hz_reader_of_a_1000_hz_producer_synchronises_at_30_hz() {
        // 33 kHz base: plant 33 ticks, camera 1100 ticks
        let pl = plan(2, &[(0, 33, 33, 1, 1100)], 1 << 40);
        // the producer has done nothing: the camera runs its release 0 and waits for
        // its release at 1100, which reads the plant's release at 1056 (visible at 1089)
        assert_eq!(pl.limit(1, &[0, 0], 1 << 30), 1100);
        assert_eq!(pl.limit(1, &[1056, 1100], 1 << 30), 1100);
        // 32 windows of the plant, one of the camera
        assert_eq!(pl.limit(1, &[1057, 1100], 1 << 30), 2200);
    }

    #[test]
    fn the_worker_that_is_furthest_behind_can_always_advance() {
        // a cycle between two processes plus a third reading both, random progress
        let wires = [
            (0, 5, 5, 1, 3),
            (1, 3, 2, 0, 5),
            (0, 5, 1, 2, 7),
            (1, 3, 3, 2, 7),
            (2, 7, 7, 0, 5),
        ];
        let pl = plan(3, &wires, 20);
        let mut done = [0u64; 3];
        let end = 5000;
        let mut rounds = 0;
        while done.iter().any(|&d| d < end) {
            let w = (0..3).min_by_key(|&i| done[i]).unwrap();
            let x = pl.limit(w, &done, end);
            assert!(x > done[w], "worker {w} stuck at {done:?}");
            done[w] = x;
            rounds += 1;
        }
        assert!(rounds < 5000);
    }

    #[test]
    fn the_recorder_rung_only_on_chunk_crossings_never_deadlocks_the_run() {
        // two workers in a loop (0 -> 1 at period 5, deadline 5; 1 -> 0 at 3, 2), both
        // read by the recorder 2; actors are picked pseudo-randomly; the recorder acts
        // only when rung since it last found nothing to do (a producer crossed a chunk,
        // or ended), as in `run_worker` / `run_recorder`
        let mut pl = plan(3, &[(0, 5, 5, 1, 3), (1, 3, 2, 0, 5)], 20);
        pl.recorder = Some(2);
        pl.channels = vec![
            ChannelPlan {
                producer: 0,
                remote: vec![1, 2],
            },
            ChannelPlan {
                producer: 1,
                remote: vec![0, 2],
            },
        ];
        assert_eq!((pl.recorder_lead, pl.recorder_chunk), (160, 40));
        for seed in 1..40u64 {
            let mut rng = seed;
            let mut done = [0u64; 3];
            let mut rung = true;
            let end = 3001;
            let mut steps = 0;
            while done.iter().any(|&d| d < end) {
                let can = |w: usize, done: &[u64; 3]| {
                    let x = pl.limit(w, done, end);
                    if w == 2 {
                        pl.recorder_due(done[2], x, end)
                    } else {
                        x > done[w]
                    }
                };
                let eligible: Vec<usize> = (0..3)
                    .filter(|&w| can(w, &done) && (w != 2 || rung))
                    .collect();
                assert!(
                    !eligible.is_empty(),
                    "seed {seed}: stuck at {done:?} (rung {rung})"
                );
                rng = rng
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let w = eligible[(rng >> 33) as usize % eligible.len()];
                let x = pl.limit(w, &done, end);
                if w == 2 {
                    done[2] = x;
                } else {
                    if pl.crosses_chunk(done[w], x) || x >= end {
                        rung = true;
                    }
                    done[w] = x;
                    // a producer never runs more than the recorder's lead ahead of it
                    assert!(done[w] <= done[2] + pl.recorder_lead, "{done:?}");
                }
                // the recorder looks when rung: finding nothing due, it sleeps
                if rung && !can(2, &done) {
                    rung = false;
                }
                steps += 1;
            }
            assert!(steps < 10_000, "seed {seed}: {steps} steps");
        }
    }
}
