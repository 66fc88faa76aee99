//! MCAP log reader (framework/src/record.rs `Log::parse`, what `dart replay` reads),
//! the recorded graph text through the graph loader, every recorded publication
//! through its wire's CDR decoder, then the replay itself (`record::replay_on` on
//! the binary's platform, as `dart replay` runs it) for logs of at most
//! [`MAX_REPLAY_SECONDS`] of logical time.
//!
//! Input: the bytes of a log file. Seeds: small logs recorded by `dart run --record`,
//! also rewritten without compression and CRCs (so mutations reach the records).
//! Properties: no panic, no allocation beyond the limit; a parsed log's messages are
//! sorted by tick and name declared topics; a replay feeds no more publications than
//! the log holds, and one without a divergence compared no more than it holds
//! either; a refused replay says why.

use crate::support::registry;
use dart_framework::graph::{self, MemSource};
use dart_framework::record::{Log, replay_on};

/// Longer logs are parsed and decoded but not replayed: a replay steps every block
/// to the log's end tick, which is the log's own length, not a bug (it would only
/// make the target slow).
pub const MAX_REPLAY_SECONDS: u64 = 2;

pub fn run(data: &[u8]) {
    let Ok(log) = Log::parse(data) else {
        return;
    };
    assert!(log.messages.windows(2).all(|w| w[0].tick <= w[1].tick));
    assert!(log.messages.iter().all(|m| m.topic < log.topics.len()));
    let src = MemSource {
        files: vec![("<log>/graph.ron".into(), log.graph_text.clone())],
    };
    let Ok(g) = graph::load_checked(&src, "<log>/graph.ron", registry(), &[]) else {
        return;
    };
    // decode each recorded publication as its wire's message type (replay's feed)
    let mut slots: Vec<Option<Box<dyn dart_framework::msg::AnySlot>>> = log
        .topics
        .iter()
        .map(|t| {
            let (b, p) = t.split_once('.')?;
            let bi = g.block(b)?;
            let spec = g.blocks[bi].spec;
            let port = spec.outputs.iter().find(|o| o.name == p)?;
            Some(port.msg.new_slot())
        })
        .collect();
    for m in &log.messages {
        if let Some(slot) = slots[m.topic].as_mut()
            && slot.decode(&m.bytes).is_ok()
        {
            let _ = slot.leaves();
        }
    }
    if log.end_tick > log.base_hz.saturating_mul(MAX_REPLAY_SECONDS) {
        return;
    }
    match replay_on(&log, registry(), &[], &[], &dart::platform()) {
        Ok(r) => {
            // without a divergence, every compared publication matched its own
            // recorded message
            let n = log.messages.len() as u64;
            assert!(r.fed <= n, "{} fed of {n}", r.fed);
            if r.divergence.is_none() {
                assert!(r.compared + r.fed <= n, "{} + {} of {n}", r.compared, r.fed);
            }
        }
        Err(e) => assert!(!e.to_string().trim().is_empty()),
    }
}
