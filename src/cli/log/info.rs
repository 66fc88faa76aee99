//! `dart log info LOG`.

use super::{InfoArgs, LogFile};
use dart::{Error, Exit};
use dart_framework::TimeBase;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// What `dart log info` gathers from one pass over the file.
#[derive(Default)]
struct Channel {
    topic: String,
    schema: String,
    encoding: String,
    count: u64,
    first_ns: Option<u64>,
    last_ns: u64,
}

pub fn info(a: &InfoArgs) -> Result<Exit, Error> {
    let f = LogFile::read(&a.log)?;
    print!("{}", describe(&f, a.graph)?);
    Ok(Exit::Ok)
}

/// The text `dart log info` prints.
fn describe(f: &LogFile, with_graph: bool) -> Result<String, String> {
    let mut header = None;
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels: Vec<(u16, Channel)> = Vec::new();
    let mut metadata = Vec::new();
    let mut messages = 0u64;
    let bar = f.progress("reading");
    let mut it = f.records()?;
    while let Some(r) = it.next() {
        bar.set(it.consumed());
        match r? {
            Record::Header(h) => header = Some(h),
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(c) if !channels.iter().any(|(id, _)| *id == c.id) => {
                channels.push((
                    c.id,
                    Channel {
                        topic: c.topic.clone(),
                        schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                        encoding: c.message_encoding.clone(),
                        ..Channel::default()
                    },
                ));
            }
            Record::Message { header, .. } => {
                messages += 1;
                if let Some((_, c)) = channels.iter_mut().find(|(id, _)| *id == header.channel_id) {
                    c.count += 1;
                    c.first_ns = Some(
                        c.first_ns
                            .map_or(header.log_time, |t| t.min(header.log_time)),
                    );
                    c.last_ns = c.last_ns.max(header.log_time);
                }
            }
            Record::Metadata(m) => metadata.push((m.name, m.metadata)),
            _ => {}
        }
    }
    drop(bar);
    let mut o = String::new();
    let size = f.buf.len() as f64 / 1e6;
    let _ = write!(o, "log: {} ({size:.1} MB)", f.path);
    if let Some(h) = &header {
        let _ = write!(
            o,
            ", MCAP profile `{}`, written by `{}`",
            h.profile, h.library
        );
    }
    o.push('\n');
    let dart = metadata.iter().find(|(n, _)| n == "dart").map(|(_, m)| m);
    let end = metadata
        .iter()
        .find(|(n, _)| n == "dart.end")
        .map(|(_, m)| m);
    let time = dart
        .and_then(|m| m.get("base_hz"))
        .and_then(|b| b.parse::<u64>().ok())
        .and_then(|b| TimeBase::new(b).ok());
    let first = channels.iter().filter_map(|(_, c)| c.first_ns).min();
    let last = channels.iter().map(|(_, c)| c.last_ns).max();
    match (first, last) {
        (Some(a), Some(b)) => {
            let _ = writeln!(
                o,
                "messages: {messages} on {} channels, from {:.3} s to {:.3} s",
                channels.len(),
                a as f64 / 1e9,
                b as f64 / 1e9
            );
        }
        _ => {
            let _ = writeln!(o, "messages: none, {} channels", channels.len());
        }
    }
    match (end, time) {
        (Some(e), Some(t)) => {
            let tick = e.get("end_tick").and_then(|s| s.parse::<u64>().ok());
            let reason = e.get("reason").map_or("?", String::as_str);
            match tick {
                Some(k) => {
                    let _ = writeln!(
                        o,
                        "duration: {:.3} s ({k} ticks at {} Hz); ended: {reason}",
                        t.seconds(k),
                        t.base_hz
                    );
                }
                None => {
                    let _ = writeln!(o, "ended: {reason}");
                }
            }
        }
        (Some(e), None) => {
            let _ = writeln!(o, "ended: {}", e.get("reason").map_or("?", String::as_str));
        }
        (None, _) => o.push_str("ended: no `dart.end` record (the recording did not finish)\n"),
    }
    match dart {
        Some(m) => {
            let _ = writeln!(
                o,
                "seed: {}; dart version {}",
                m.get("seed").map_or("?", String::as_str),
                m.get("version").map_or("?", String::as_str)
            );
            match f.dart().and_then(|d| d.load(&f.path)) {
                Ok((g, _)) => {
                    let _ = writeln!(
                        o,
                        "graph: {} blocks (base {} Hz):",
                        g.blocks.len(),
                        g.time.base_hz
                    );
                    for b in &g.blocks {
                        let _ = writeln!(o, "  {:<16} {:<22} {:>5} Hz", b.name, b.kind, b.rate_hz);
                    }
                }
                Err(e) => {
                    let _ = writeln!(o, "graph: stored, but {e}");
                }
            }
            if with_graph && let Some(text) = m.get("graph") {
                let _ = writeln!(o, "graph file:\n{text}");
            }
        }
        None => {
            o.push_str("graph: no `dart` metadata record (not written by `dart run --record`)\n")
        }
    }
    // every other metadata record as it is: the platform record and anything newer
    for (name, m) in &metadata {
        if name == "dart" || name == "dart.end" {
            continue;
        }
        let _ = writeln!(o, "metadata `{name}`:");
        for (k, v) in m {
            let v = if v.contains('\n') {
                format!("({} lines)", v.lines().count())
            } else {
                v.clone()
            };
            let _ = writeln!(o, "  {k}: {v}");
        }
    }
    if !metadata.iter().any(|(n, _)| n == "dart.platform") {
        o.push_str("platform: not recorded (a log written before the `dart.platform` record)\n");
    }
    let _ = writeln!(
        o,
        "channels:\n  {:<22} {:<34} {:>8} {:>9} {:>9} {:>9}",
        "topic", "schema", "messages", "rate (Hz)", "first (s)", "last (s)"
    );
    for (_, c) in &channels {
        let span = c.first_ns.map_or(0, |f| c.last_ns - f) as f64 / 1e9;
        let rate = if c.count > 1 && span > 0.0 {
            format!("{:.1}", (c.count - 1) as f64 / span)
        } else {
            "-".into()
        };
        let (a, b) = match c.first_ns {
            Some(f) => (
                format!("{:.3}", f as f64 / 1e9),
                format!("{:.3}", c.last_ns as f64 / 1e9),
            ),
            None => ("-".into(), "-".into()),
        };
        let schema = if c.encoding == "cdr" {
            c.schema.clone()
        } else {
            format!("{} ({})", c.schema, c.encoding)
        };
        let _ = writeln!(
            o,
            "  {:<22} {:<34} {:>8} {:>9} {:>9} {:>9}",
            c.topic, schema, c.count, rate, a, b
        );
    }
    Ok(o)
}
