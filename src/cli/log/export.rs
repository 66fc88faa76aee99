//! `dart log export LOG --csv DIR [--wires ...]`.

use super::{Decoders, ExportArgs, LogFile, cell, decode};
use dart::{Error, Exit};
use dart_framework::TimeBase;
use mcap::records::Record;
use std::collections::BTreeMap;

struct Out {
    topic: String,
    path: std::path::PathBuf,
    w: csv::Writer<std::fs::File>,
    rows: u64,
}

pub fn export(a: &ExportArgs) -> Result<Exit, Error> {
    let f = LogFile::read(&a.log)?;
    let (files, rows) = export_csv(&f, &a.csv, &a.wires)?;
    println!(
        "exported {rows} messages of {files} channels from {} to {}",
        f.path,
        a.csv.display()
    );
    Ok(Exit::Ok)
}

/// Writes `dir/TOPIC.csv` for every channel of the log (or those in `wires`): header
/// `tick,time_s,PORT.LEAF...` (the columns `dart block` reads), one row per message
/// in file order. Returns (files, rows).
pub fn export_csv(
    f: &LogFile,
    dir: &std::path::Path,
    wires: &[String],
) -> Result<(usize, u64), String> {
    let meta = f.dart()?;
    let (graph, wiring) = meta.load(&f.path)?;
    let time = TimeBase::new(meta.base_hz).map_err(|e| format!("{}: base rate: {e}", f.path))?;
    dart::output::create_dir("--csv", dir).map_err(|e| e.to_string())?;
    let mut decoders = Decoders::new();
    let mut outs: BTreeMap<u16, Out> = BTreeMap::new();
    let mut seen = Vec::new();
    let bar = f.progress("exporting");
    let mut it = f.records()?;
    while let Some(r) = it.next() {
        bar.set(it.consumed());
        match r? {
            Record::Channel(c) => {
                seen.push(c.topic.clone());
                if !(wires.is_empty() || wires.contains(&c.topic)) || outs.contains_key(&c.id) {
                    continue;
                }
                let (topic, msg) = decoders.channel(&f.path, &wiring, c.id, &c.topic)?;
                let ch = &wiring.channels[wiring.channel(&topic).unwrap_or_default()];
                let port = graph.blocks[ch.block].spec.outputs[ch.port].name;
                let path = dir.join(format!("{topic}.csv"));
                let file = dart_framework::files::create(&path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                let mut w = csv::Writer::from_writer(file);
                let mut header = vec!["tick".to_string(), "time_s".to_string()];
                header.extend(msg.columns().iter().map(|c| format!("{port}.{c}")));
                w.write_record(&header)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                outs.insert(
                    c.id,
                    Out {
                        topic,
                        path,
                        w,
                        rows: 0,
                    },
                );
            }
            Record::Message { header, data } => {
                let Some(out) = outs.get_mut(&header.channel_id) else {
                    continue;
                };
                let Some((_, msg)) = decoders.get(header.channel_id) else {
                    continue;
                };
                let tick = time.tick_from_nanos(header.log_time);
                let leaves = decode(*msg, &data).map_err(|e| {
                    format!(
                        "{}: message {} of `{}` at tick {tick}: {e}",
                        f.path, out.rows, out.topic
                    )
                })?;
                let mut row = Vec::with_capacity(leaves.len() + 2);
                row.push(tick.to_string());
                row.push(format!("{:?}", time.seconds(tick)));
                row.extend(leaves.iter().map(|(_, v)| cell(v)));
                out.w
                    .write_record(&row)
                    .map_err(|e| format!("{}: {e}", out.path.display()))?;
                out.rows += 1;
            }
            _ => {}
        }
    }
    for w in wires {
        if !seen.contains(w) {
            return Err(format!(
                "--wires: `{w}` is not a channel of {} (channels: {})",
                f.path,
                seen.join(", ")
            ));
        }
    }
    let mut rows = 0;
    for out in outs.values_mut() {
        out.w
            .flush()
            .map_err(|e| format!("{}: {e}", out.path.display()))?;
        rows += out.rows;
    }
    Ok((outs.len(), rows))
}
