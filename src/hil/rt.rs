//! Real-time HIL (docs/hil.md, "Real time over UDP"): samples cross as they are
//! published, numbered per wire channel, each in one or more `Data` datagrams of window
//! 0 (a rendered 660x660 frame is 380). The receiver reassembles them ([`Reassembly`]):
//! a sample is delivered only whole; one that misses a chunk when a later sample of its
//! channel starts (or the session ends) is dropped and counted, never delivered in part.
//! [`SafeWatch`] reports what the stack's safe behaviours did once the peer went quiet.

use super::proto::{self, Data, MAX_CHUNK};
use dart_framework::Tick;
use dart_framework::exec::Observer;
use dart_framework::msg::{AnySlot, FlightMode, Health, MixerStatus, Slot};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Calls `each` with the `Data` payload of every chunk (at most [`MAX_CHUNK`] bytes of
/// the sample) of sample `index` of wire channel `wire`, in chunk order. A sample larger
/// than [`proto::MAX_SAMPLE`] gives none.
pub fn split(wire: u16, index: u32, tick: Tick, bytes: &[u8], mut each: impl FnMut(&[u8])) {
    if bytes.len() > proto::MAX_SAMPLE {
        return;
    }
    let n = proto::chunk_count(bytes.len());
    let mut p = Vec::with_capacity(proto::DATA_HEADER + MAX_CHUNK.min(bytes.len()));
    for c in 0..n {
        let from = (c * MAX_CHUNK).min(bytes.len());
        let to = (from + MAX_CHUNK).min(bytes.len());
        p.clear();
        Data {
            channel: wire,
            chunk: c as u16,
            chunks: n as u16,
            index,
            len: bytes.len() as u32,
            tick,
            bytes: &bytes[from..to],
        }
        .encode(&mut p);
        each(&p);
    }
}

/// What the reassembly counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RtCounts {
    /// Samples delivered whole.
    pub delivered: u64,
    /// Samples of which no datagram arrived (gaps in a channel's sample numbers).
    pub lost: u64,
    /// Samples of which some chunks arrived but not all: dropped, never delivered.
    pub incomplete: u64,
    /// Chunks of a sample already delivered, dropped or superseded (reordered,
    /// duplicated).
    pub stale: u64,
    /// Chunks that contradict the chunks already held of their sample (length, tick or
    /// chunk count): damaged beyond the CRC.
    pub inconsistent: u64,
}

/// A sample being put together.
struct Partial {
    index: u32,
    tick: Tick,
    len: usize,
    chunks: Vec<bool>,
    have: usize,
    bytes: Vec<u8>,
}

/// The reassembly of one wire channel's samples, in sample-number order: chunks of the
/// sample in progress are collected; a later sample number drops the one in progress if
/// incomplete; anything older is stale.
#[derive(Default)]
pub struct Reassembly {
    /// Highest sample number seen (delivered, dropped or in progress).
    seen: Option<u32>,
    part: Option<Partial>,
    pub counts: RtCounts,
}

impl Reassembly {
    /// Files one chunk; returns `(tick, bytes)` of the sample it completes.
    pub fn push(&mut self, d: &Data<'_>) -> Option<(Tick, Vec<u8>)> {
        let newer = self.seen.is_none_or(|s| d.index > s);
        if newer {
            if let Some(s) = self.seen {
                self.counts.lost += u64::from(d.index - s - 1);
            } else {
                self.counts.lost += u64::from(d.index);
            }
            self.seen = Some(d.index);
            if self.part.take().is_some() {
                self.counts.incomplete += 1;
            }
            let len = d.len as usize;
            self.part = Some(Partial {
                index: d.index,
                tick: d.tick,
                len,
                chunks: vec![false; usize::from(d.chunks)],
                have: 0,
                bytes: vec![0; len],
            });
        }
        let Some(p) = self.part.as_mut().filter(|p| p.index == d.index) else {
            // an older sample's, or the current one's after it was delivered
            self.counts.stale += 1;
            return None;
        };
        if p.tick != d.tick || p.len != d.len as usize || p.chunks.len() != usize::from(d.chunks) {
            self.counts.inconsistent += 1;
            return None;
        }
        let c = usize::from(d.chunk);
        if p.chunks[c] {
            self.counts.stale += 1;
            return None;
        }
        p.chunks[c] = true;
        p.have += 1;
        let from = c * MAX_CHUNK;
        p.bytes[from..from + d.bytes.len()].copy_from_slice(d.bytes);
        if p.have < p.chunks.len() {
            return None;
        }
        let p = self.part.take()?;
        self.counts.delivered += 1;
        Some((p.tick, p.bytes))
    }

    /// The session is over: a sample still in progress is incomplete.
    pub fn finish(&mut self) {
        if self.part.take().is_some() {
            self.counts.incomplete += 1;
        }
    }
}

/// The sum of several channels' counts.
pub fn total(counts: impl IntoIterator<Item = RtCounts>) -> RtCounts {
    counts
        .into_iter()
        .fold(RtCounts::default(), |a, c| RtCounts {
            delivered: a.delivered + c.delivered,
            lost: a.lost + c.lost,
            incomplete: a.incomplete + c.incomplete,
            stale: a.stale + c.stale,
            inconsistent: a.inconsistent + c.inconsistent,
        })
}

/// A health counter that grew after the peer went quiet.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SafeAction {
    /// `block.counter`.
    pub counter: String,
    /// How much it grew after the last datagram.
    pub grew: u64,
    /// The first publication tick at which it had grown.
    pub first_tick: Tick,
}

/// Most growth events kept per counter (the last ones: only those after the peer went
/// quiet matter, and a run ends a timeout after that).
const KEEP: usize = 8192;

/// What a watched channel is.
enum Watched {
    /// A block's health output: its counters' names.
    Health(Vec<&'static str>),
    /// A mixer's status: `failsafe_events`.
    Mixer,
    /// A flight mode: times it turned manual (autonomous off), and its last value.
    Mode(Option<bool>, u64),
}

/// Watches every block's health counters (`block.health`), every mixer status and
/// every flight mode, so that when the peer goes quiet the run can say which safe
/// behaviours acted and when: a stale pose holds the controller
/// (`control.held_steps`), stale telemetry turns the mode manual (`mode.link_timeouts`,
/// `mode.mode manual`), a silent cyber-pilot makes the mixer hand back to the pilot
/// (`mixer.status failsafe_events`). `last_heard` is the tick of the last datagram
/// from the peer, set by whoever receives.
pub struct SafeWatch {
    /// Per channel: its display name and what it is, if watched.
    watched: Vec<Option<(String, Watched)>>,
    /// Per (channel, counter): (tick, value) at each change, the last [`KEEP`].
    events: Vec<Vec<VecDeque<(Tick, u64)>>>,
    pub last_heard: Arc<AtomicU64>,
}

impl SafeWatch {
    pub fn new(graph: &dart_framework::Graph, wiring: &dart_framework::exec::Wiring) -> Self {
        let watched: Vec<Option<(String, Watched)>> = wiring
            .channels
            .iter()
            .map(|c| {
                let b = &graph.blocks[c.block];
                let port = &b.spec.outputs[c.port];
                if port.name == dart_framework::block::HEALTH_PORT && !port.counters.is_empty() {
                    let n: Vec<&'static str> = port.counters.iter().map(|s| s.name).collect();
                    Some((b.name.clone(), Watched::Health(n)))
                } else if c.msg.name == "MixerStatus" {
                    Some((c.name.clone(), Watched::Mixer))
                } else if c.msg.name == "FlightMode" {
                    Some((c.name.clone(), Watched::Mode(None, 0)))
                } else {
                    None
                }
            })
            .collect();
        let events = watched
            .iter()
            .map(|w| match w {
                Some((_, Watched::Health(n))) => n.len().min(dart_framework::msg::MAX_COUNTERS),
                Some(_) => 1,
                None => 0,
            })
            .map(|n| vec![VecDeque::new(); n])
            .collect();
        Self {
            watched,
            events,
            last_heard: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The counters that grew after tick `after`, in the order they first did.
    pub fn after(&self, after: Tick) -> Vec<SafeAction> {
        let mut out = Vec::new();
        for (ci, w) in self.watched.iter().enumerate() {
            let Some((name, what)) = w else { continue };
            for (k, ev) in self.events[ci].iter().enumerate() {
                // counters start at 0
                let base = ev
                    .iter()
                    .rev()
                    .find(|(t, _)| *t <= after)
                    .map_or(0, |e| e.1);
                let Some(first) = ev.iter().find(|(t, _)| *t > after) else {
                    continue;
                };
                let last = ev.back().map_or(0, |e| e.1);
                if last > base {
                    out.push(SafeAction {
                        counter: match what {
                            Watched::Health(n) => format!("{name}.{}", n[k]),
                            Watched::Mixer => format!("{name} failsafe_events"),
                            Watched::Mode(..) => format!("{name} manual"),
                        },
                        grew: last - base,
                        first_tick: first.0,
                    });
                }
            }
        }
        out.sort_by_key(|a| a.first_tick);
        out
    }

    /// The tick of the last datagram from the peer.
    pub fn heard(&self) -> Tick {
        self.last_heard.load(Ordering::Acquire)
    }
}

impl Observer for SafeWatch {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let Some(Some((_, what))) = self.watched.get_mut(ch) else {
            return;
        };
        let any = slot.as_any();
        let mut values = [0u64; dart_framework::msg::MAX_COUNTERS];
        let n = match what {
            Watched::Health(names) => {
                let Some(h) = any.downcast_ref::<Slot<Health>>() else {
                    return;
                };
                values = h.value.counts;
                names.len().min(values.len())
            }
            Watched::Mixer => {
                let Some(m) = any.downcast_ref::<Slot<MixerStatus>>() else {
                    return;
                };
                values[0] = m.value.failsafe_events;
                1
            }
            Watched::Mode(last, manual) => {
                let Some(m) = any.downcast_ref::<Slot<FlightMode>>() else {
                    return;
                };
                if *last == Some(true) && !m.value.autonomous {
                    *manual += 1;
                }
                *last = Some(m.value.autonomous);
                values[0] = *manual;
                1
            }
        };
        for (k, ev) in self.events[ch].iter_mut().enumerate().take(n) {
            let v = values[k];
            if ev.back().is_none_or(|e| e.1 != v) {
                if ev.len() == KEEP {
                    ev.pop_front();
                }
                ev.push_back((tick, v));
            }
        }
    }
}

/// "control.held_steps +95 from 2.362 s, mode.link_timeouts +1 from 2.661 s", or "none".
pub fn describe(actions: &[SafeAction], base_hz: u64) -> String {
    if actions.is_empty() {
        return "none".into();
    }
    actions
        .iter()
        .map(|a| {
            format!(
                "{} +{} from {:.3} s",
                a.counter,
                a.grew,
                a.first_tick as f64 / base_hz as f64
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The datagram payloads of a sample, decoded back.
    fn chunks(index: u32, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut v = Vec::new();
        split(3, index, 1000 + u64::from(index), bytes, |p| {
            v.push(p.to_vec())
        });
        v
    }

    fn frame(i: u32) -> Vec<u8> {
        (0..435_600 + 20)
            .map(|j| (j as u32 * 7 + i) as u8)
            .collect()
    }

    #[test]
    fn a_frame_is_380_chunks_and_reassembles_in_any_order() {
        let f = frame(0);
        let mut c = chunks(0, &f);
        assert_eq!(c.len(), 380);
        assert!(c.iter().all(|p| p.len() <= proto::DATA_HEADER + MAX_CHUNK));
        c.reverse();
        c.swap(10, 200);
        let mut r = Reassembly::default();
        let mut got = None;
        for (i, p) in c.iter().enumerate() {
            let out = r.push(&Data::decode(p).unwrap());
            assert_eq!(out.is_some(), i == 379, "chunk {i}");
            got = got.or(out);
        }
        assert_eq!(got, Some((1000, f)));
        // a repeated chunk after delivery is stale, nothing is delivered twice
        assert_eq!(r.push(&Data::decode(&c[5]).unwrap()), None);
        assert_eq!(
            r.counts,
            RtCounts {
                delivered: 1,
                stale: 1,
                ..Default::default()
            }
        );
    }

    #[test]
    fn a_frame_missing_a_chunk_is_dropped_and_counted_never_half_delivered() {
        let mut r = Reassembly::default();
        let mut delivered = Vec::new();
        // frame 0 misses chunk 17; frame 1 is whole; frame 2 never comes; frame 3 whole,
        // with a late chunk of frame 0 in between; frame 4 misses its last chunk
        for (i, skip) in [(0u32, Some(17)), (1, None), (3, None), (4, Some(379))] {
            for (c, p) in chunks(i, &frame(i)).iter().enumerate() {
                if Some(c) == skip {
                    continue;
                }
                if let Some(s) = r.push(&Data::decode(p).unwrap()) {
                    delivered.push(s);
                }
                if i == 3 && c == 100 {
                    let late = &chunks(0, &frame(0))[17];
                    assert_eq!(r.push(&Data::decode(late).unwrap()), None);
                }
            }
        }
        r.finish();
        assert_eq!(delivered, vec![(1001, frame(1)), (1003, frame(3))]);
        assert_eq!(
            r.counts,
            RtCounts {
                delivered: 2,
                lost: 1,
                incomplete: 2,
                stale: 1,
                inconsistent: 0,
            }
        );
    }

    #[test]
    fn a_chunk_that_contradicts_its_sample_is_counted() {
        let mut r = Reassembly::default();
        let a = chunks(0, &frame(0));
        r.push(&Data::decode(&a[0]).unwrap());
        // the same sample number with another length
        let b = chunks(0, &[1, 2, 3]);
        assert_eq!(r.push(&Data::decode(&b[0]).unwrap()), None);
        assert_eq!(r.counts.inconsistent, 1);
        // small samples are one chunk each and deliver at once
        let mut r = Reassembly::default();
        for i in 0..5 {
            let c = chunks(i, &[i as u8; 10]);
            assert_eq!(c.len(), 1);
            assert_eq!(
                r.push(&Data::decode(&c[0]).unwrap()),
                Some((1000 + u64::from(i), vec![i as u8; 10]))
            );
        }
        assert_eq!(r.counts.delivered, 5);
    }
}
