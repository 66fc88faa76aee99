//! One rate class: its thread's periodic loop and the release of one block (LET reads
//! from the rings, the step, stamped publication, statistics).

use super::link::{ClassLink, Inbox, Link};
use super::shared::{Live, Shared};
use crate::block::{Block, BlockSpec, Context, Io};
use crate::exec::let_ring::{Pick, Pinned};
use crate::exec::stats::Histogram;
use crate::exec::sys;
use crate::msg::{AnySlot, Health};
use crate::registry::MAX_INPUTS;
use crate::time::Tick;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::Ordering;

/// A block ready to run in a class thread.
pub(super) struct RtNode {
    pub(super) index: usize,
    pub(super) block: Box<dyn Block>,
    pub(super) rng: ChaCha8Rng,
    pub(super) deadline: Tick,
    pub(super) rate_hz: u32,
    pub(super) k: u64,
    pub(super) prev_release: Option<Tick>,
    pub(super) inputs: Vec<Option<usize>>,
    /// Per input: the ring it reads (its channel's, or its class's ring of a channel
    /// produced elsewhere).
    pub(super) rings: Vec<Option<usize>>,
    /// Per input: ticks without a publication after which it is stale.
    pub(super) stale_after: Vec<Tick>,
    /// A never-published slot per input (what a release sees before any publication).
    pub(super) empty: Vec<Box<dyn AnySlot>>,
    pub(super) outputs: Vec<usize>,
    pub(super) pending: Vec<Box<dyn AnySlot>>,
    /// The lockstep executor swaps pending and published slots; a second pending slot
    /// per output reproduces that exactly for blocks that write outputs in place.
    pub(super) spare: Vec<Box<dyn AnySlot>>,
    pub(super) stats: BlockStats,
    pub(super) spec: BlockSpec,
    pub(super) health: Health,
}

#[derive(Default)]
pub(super) struct BlockStats {
    pub(super) releases: u64,
    pub(super) jitter: Histogram,
    pub(super) exec: Histogram,
    pub(super) misses: u64,
    pub(super) first_miss: Option<Tick>,
}

pub(super) struct Class {
    pub(super) rate_hz: u32,
    pub(super) period: Tick,
    pub(super) nodes: Vec<RtNode>,
    /// (channel, ring) of every channel produced elsewhere that the class reads.
    pub(super) outside: Vec<(usize, usize)>,
}

impl Class {
    /// The class's connection to the outside, opened in its thread.
    pub(super) fn open_link(&self, link: &dyn Link) -> Result<Box<dyn ClassLink>, String> {
        let blocks: Vec<usize> = self.nodes.iter().map(|n| n.index).collect();
        let inputs: Vec<usize> = self.outside.iter().map(|(c, _)| *c).collect();
        link.open(self.rate_hz, &blocks, &inputs)
    }
}

/// The periodic loop of one rate class.
pub(super) fn class_loop(
    s: &Shared,
    class: &mut Class,
    live: &Live,
    link: &mut Option<Box<dyn ClassLink>>,
) {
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
        if let Some(l) = link.as_mut() {
            l.poll(
                t,
                &mut Inbox {
                    shared: s,
                    rings: &class.outside,
                },
            );
        }
        for n in class.nodes.iter_mut() {
            release(s, n, t, ideal, start, live, link);
        }
        k += 1;
        live.done_next.store(t + class.period, Ordering::Release);
        live.releases.fetch_add(1, Ordering::Relaxed);
    }
    live.done_next.store(u64::MAX, Ordering::Release);
}

/// One release of one block at tick `t` (ideal wall time `ideal`).
fn release(
    s: &Shared,
    n: &mut RtNode,
    t: Tick,
    ideal: u64,
    start: u64,
    live: &Live,
    link: &mut Option<Box<dyn ClassLink>>,
) {
    let begin = sys::now_ns();
    let RtNode {
        index,
        block,
        rng,
        rate_hz,
        k,
        prev_release,
        inputs,
        rings,
        stale_after,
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
            let ring = rings.get(i).copied().flatten().and_then(|r| s.rings.get(r));
            let (Some(ring), Some(pb)) = (ring, s.wiring.channels.get(ch).map(|c| c.block)) else {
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
        let mut io = Io::new(spec, &refs[..n_in], pending, *prev_release)
            .with_health(health)
            .with_staleness(t, stale_after);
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
        if let Some(l) = link.as_mut() {
            l.output(*index, ch, stamp, &*pending[i]);
        }
        std::mem::swap(&mut pending[i], &mut spare[i]);
    }
    if let Some(p) = s.producers.get(*index) {
        p.completed.store(*k + 1, Ordering::Release);
    }
    if let Some(l) = link.as_mut() {
        l.completed(*index, *k + 1);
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
