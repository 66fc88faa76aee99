//! MCAP log reader (framework/src/record.rs `Log::parse`, what `dart replay` reads),
//! then the recorded graph text through the graph loader and every recorded
//! publication through its wire's CDR decoder, as replay feeds them.
//!
//! Input: the bytes of a log file. Seeds: small logs recorded by `dart run --record`,
//! also rewritten without compression and CRCs (so mutations reach the records).
//! Properties: no panic, no allocation beyond the limit; a parsed log's messages are
//! sorted by tick and name declared topics.
#![no_main]

use dart_framework::Registry;
use dart_framework::graph::{self, MemSource};
use dart_framework::record::Log;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn registry() -> &'static Registry {
    static R: OnceLock<Registry> = OnceLock::new();
    R.get_or_init(dart::registry)
}

fuzz_target!(|data: &[u8]| {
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
});
