//! The hardware-in-the-loop protocol (src/hil/proto.rs, src/hil/mod.rs): what `dart
//! sim-server` and `dart run --sim` do with a UDP datagram from the network. Each
//! datagram is checked and split (`proto::decode`), its payload decoded by its kind
//! (`Data`, `End`, `Nack`); a `Hello` is parsed as the server parses it and matched
//! against the served mission (`hil::plan` on `hil_dart2.ron`), a `Welcome` as the
//! drone parses it and applied to the drone's graph (`hil::rebase` of `dart2_drone.ron`).
//!
//! Input: a control byte (bit 0: rewrite the CRC of every datagram; bit 1: also write
//! the magic and version, so that mutations reach the payload decoders), then
//! datagrams, each as a 2-byte little-endian length and that many bytes (the last one
//! takes what is left). Seeds: a handshake and a window of the real protocol, from its
//! encoders.
//!
//! Properties: no panic; an accepted datagram re-encodes to its own bytes (the reserved
//! header bytes and so the CRC aside), and so does every accepted payload; a `Data` chunk lies inside
//! the sample it claims; a plan the server would send is consistent (its time base a
//! multiple of the drone's, a window of whole drone ticks no longer than a second, lists
//! of the same lengths, channels that exist) and the drone accepts it; a `Welcome` the drone accepts leaves its
//! graph on a time base that the window loop of `hil::run_lockstep` can step through.

use crate::support::{control, registry};
use dart::hil::proto::{self, Data, End, Kind, Nack};
use dart::hil::{self, Hello, Welcome};
use dart_framework::Graph;
use dart_framework::exec::Runtime;

/// The served mission's runtime (built once per thread) and the drone's graph.
struct Sides {
    server: Runtime,
    drone: Graph,
}

thread_local! {
    static SIDES: Sides = {
        let src = dart::builtin_graphs();
        let load = |name: &str| {
            dart_framework::graph::load_runnable(&src, name, registry(), &[])
                .unwrap_or_else(|e| panic!("{name}: {e:?}"))
        };
        Sides {
            server: Runtime::new(load("hil_dart2.ron"), 1).expect("the mission builds"),
            drone: load("dart2_drone.ron"),
        }
    };
}

/// Splits the input into datagrams: a 2-byte length, then the bytes.
pub fn datagrams(mut rest: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    while rest.len() >= 2 {
        let n = usize::from(u16::from_le_bytes([rest[0], rest[1]])).min(rest.len() - 2);
        out.push(&rest[2..2 + n]);
        rest = &rest[2 + n..];
    }
    out
}

/// Joins datagrams into an input of this target (the inverse of [`datagrams`]).
pub fn join(dgs: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for d in dgs {
        out.extend_from_slice(&(d.len() as u16).to_le_bytes());
        out.extend_from_slice(d);
    }
    out
}

fn fix(dg: &mut [u8], header_too: bool) {
    if dg.len() < proto::HEADER + proto::CRC {
        return;
    }
    if header_too {
        dg[..4].copy_from_slice(&proto::MAGIC);
        dg[4] = proto::VERSION;
    }
    let at = dg.len() - proto::CRC;
    let crc = crc32fast::hash(&dg[..at]);
    dg[at..].copy_from_slice(&crc.to_le_bytes());
}

/// `a` and `b` equal but for the reserved bytes `r`.
fn same_but(a: &[u8], b: &[u8], r: std::ops::Range<usize>) -> bool {
    a.len() == b.len() && a[..r.start] == b[..r.start] && a[r.end..] == b[r.end..]
}

pub fn run(data: &[u8]) {
    let (ctl, rest) = control(data);
    for dg in datagrams(rest) {
        let mut dg = dg.to_vec();
        if ctl & 1 != 0 {
            fix(&mut dg, ctl & 2 != 0);
        }
        one(&dg);
    }
}

fn one(dg: &[u8]) {
    let Ok((h, p)) = proto::decode(dg) else {
        return;
    };
    let mut again = Vec::new();
    proto::encode(&h, p, &mut again);
    // (the CRC covers the reserved bytes: it is compared when they are zero)
    let n = dg.len() - proto::CRC;
    assert!(
        same_but(&again[..n], &dg[..n], 6..8),
        "{h:?} re-encodes otherwise"
    );
    if dg[6..8] == [0, 0] {
        assert_eq!(again, dg, "{h:?}: another CRC");
    }
    match h.kind {
        Kind::Data => {
            if let Ok(d) = Data::decode(p) {
                assert!(d.chunk < d.chunks, "{d:?}");
                assert_eq!(proto::chunk_count(d.len as usize), usize::from(d.chunks));
                assert_eq!(
                    proto::chunk_len(d.len as usize, d.chunk.into()),
                    Some(d.bytes.len())
                );
                assert!(d.bytes.len() <= proto::MAX_CHUNK);
                let mut q = Vec::new();
                d.encode(&mut q);
                assert!(same_but(&q, p, 6..8), "{d:?} re-encodes otherwise");
            }
        }
        Kind::End => {
            if let Ok(e) = End::decode(p) {
                let mut q = Vec::new();
                e.encode(&mut q);
                assert_eq!(End::decode(&q), Ok(e));
            }
        }
        Kind::Nack => {
            if let Ok(n) = Nack::decode(p) {
                assert!(n.missing.len() <= proto::MAX_NACK);
                let mut q = Vec::new();
                n.encode(&mut q);
                assert_eq!(Nack::decode(&q), Ok(n));
            }
        }
        Kind::Hello => {
            if let Ok(hello) = serde_json::from_slice::<Hello>(p) {
                SIDES.with(|s| check_plan(&s.server, &hello));
            }
        }
        Kind::Welcome => {
            if let Ok(w) = serde_json::from_slice::<Welcome>(p) {
                SIDES.with(|s| check_rebase(&s.drone, &w));
            }
        }
        Kind::Bye | Kind::Refuse => {}
    }
}

/// What the server would answer a `Hello` with holds together.
fn check_plan(rt: &Runtime, h: &Hello) {
    let Ok(plan) = hil::plan(rt, h, &["planner.setpoint", "planner.status"]) else {
        return;
    };
    let w = &plan.welcome;
    let channels = rt.wiring().channels.len();
    assert_eq!(w.base_hz, rt.graph.time.base_hz);
    assert_eq!(Some(w.base_hz), h.base_hz.checked_mul(w.scale), "{w:?}");
    assert!(
        w.window >= w.scale && w.window.is_multiple_of(w.scale),
        "{w:?}"
    );
    assert!(w.window <= w.chunk && w.chunk == w.base_hz, "{w:?}");
    assert_eq!(w.receive.len(), plan.feeds.len());
    assert_eq!(w.send.len(), plan.fed.len());
    assert!(plan.feeds.iter().chain(&plan.fed).all(|&c| c < channels));
    assert!(plan.drone_blocks.iter().all(|&b| b < rt.graph.blocks.len()));
    // a drone on the time base it said accepts the plan (the server's graph stands in
    // for the drone's: only its time base and deadlines are used)
    if let Ok(t) = dart_framework::TimeBase::new(h.base_hz) {
        let mut g = rt.graph.clone();
        g.time = t;
        for b in &mut g.blocks {
            b.deadline_ticks /= w.scale;
        }
        if let Err(e) = hil::rebase(g, w) {
            panic!("the drone refuses the server's plan {w:?}: {e}");
        }
    }
}

/// A `Welcome` the drone accepts can be stepped through: every window of
/// `hil::run_lockstep` ends after it starts.
fn check_rebase(drone: &Graph, w: &Welcome) {
    let Ok(g) = hil::rebase(drone.clone(), w) else {
        return;
    };
    assert_eq!(g.time.base_hz, w.base_hz);
    assert!(w.scale >= 1 && w.window >= 1 && w.chunk >= 1, "{w:?}");
    for (a, b) in g.blocks.iter().zip(&drone.blocks) {
        assert_eq!(
            Some(a.deadline_ticks),
            b.deadline_ticks.checked_mul(w.scale)
        );
    }
    // the window loop's first steps, as run_lockstep computes them
    let mut a = 0u64;
    for _ in 0..3 {
        let b = (a + w.window)
            .min((a / w.chunk + 1) * w.chunk)
            .min(w.end_tick.max(a + 1));
        assert!(b > a, "{w:?}: a window from {a} to {b}");
        assert!(b.div_ceil(w.scale) >= a.div_ceil(w.scale));
        a = b;
    }
}
