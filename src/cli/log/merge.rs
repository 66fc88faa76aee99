//! `dart log merge LOG... -o OUT`: the logs of one run, recorded by several processes,
//! as one log that `dart replay` and the other log tools read like a single-process
//! recording.
//!
//! Rules (generic: nothing here depends on how the processes split the graph):
//! * every input holds a `dart` record with the same graph text, seed and base rate;
//! * each wire (topic) is recorded in one input only: two recordings of one wire would
//!   be ambiguous, so that is an error naming both files;
//! * messages are written ordered by (tick, channel order of the graph's wiring), a
//!   stable sort, so that publications of one wire keep their order;
//! * metadata records other than `dart` and `dart.end` are copied, identical ones once;
//! * the end record is the run's end: the earliest end among inputs that stopped (a
//!   fault or a stop in one process ends the run), else the latest duration end.

use super::{LogFile, MergeArgs};
use dart::{Error, Exit};
use mcap::records::{MessageHeader, Metadata, Record};
use std::collections::BTreeMap;

/// A channel record: id, topic, schema id, message encoding, metadata.
type ChannelRecord = (u16, String, u16, String, BTreeMap<String, String>);

/// One input's records that the merge needs.
#[derive(Default)]
struct Input {
    profile: String,
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: Vec<ChannelRecord>,
    messages: Vec<(MessageHeader, Vec<u8>)>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
}

fn read(f: &LogFile) -> Result<Input, String> {
    let mut i = Input::default();
    let bar = f.progress("reading");
    let mut it = f.records()?;
    while let Some(r) = it.next() {
        bar.set(it.consumed());
        match r? {
            Record::Header(h) => i.profile = h.profile,
            Record::Schema { header, data } => {
                i.schemas
                    .insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) if !i.channels.iter().any(|x| x.0 == c.id) => {
                i.channels
                    .push((c.id, c.topic, c.schema_id, c.message_encoding, c.metadata));
            }
            Record::Message { header, data } => i.messages.push((header, data.into_owned())),
            Record::Metadata(m) => i.metadata.push((m.name, m.metadata)),
            _ => {}
        }
    }
    Ok(i)
}

pub fn merge(a: &MergeArgs) -> Result<Exit, Error> {
    if a.logs.contains(&a.output) {
        return Err(Error::Input(format!(
            "-o {}: the output is also an input; write the merged log elsewhere",
            a.output
        )));
    }
    // the merged log must be readable again (`dart replay` and these tools read at most
    // MAX_LOG_BYTES), and the inputs are held in memory together: bound their sum
    let limit = dart::load::MAX_LOG_BYTES;
    let mut total = 0u64;
    for p in &a.logs {
        total += std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        if total > limit {
            return Err(Error::Input(format!(
                "dart log merge: the logs up to {p} hold {} together, more than the {} a log \
                 may have (the merged log could not be read back); merge fewer",
                dart_framework::files::size_text(total),
                dart_framework::files::size_text(limit)
            )));
        }
    }
    let files: Vec<LogFile> = a
        .logs
        .iter()
        .map(|p| LogFile::read(p))
        .collect::<Result<_, _>>()?;
    let n = merge_files(&files, &a.output)?;
    println!(
        "merged {n} messages of {} logs into {}",
        files.len(),
        a.output
    );
    Ok(Exit::Ok)
}

/// Merges `files` into a new log at `out`; returns the number of messages.
pub fn merge_files(files: &[LogFile], out: &str) -> Result<u64, String> {
    let first = files.first().ok_or("dart log merge: no input log")?;
    let meta = first.dart()?;
    for f in &files[1..] {
        let m = f.dart()?;
        for (what, same) in [
            ("graph", m.graph == meta.graph),
            ("seed", m.seed == meta.seed),
            ("base rate", m.base_hz == meta.base_hz),
        ] {
            if !same {
                return Err(format!(
                    "{} and {}: different {what}: not logs of one run",
                    first.path, f.path
                ));
            }
        }
    }
    let (_, wiring) = meta.load(&first.path)?;
    let inputs: Vec<Input> = files.iter().map(read).collect::<Result<_, _>>()?;
    // every wire in one input only; its place in the wiring gives the order
    let mut owner: BTreeMap<&str, usize> = BTreeMap::new();
    for (k, inp) in inputs.iter().enumerate() {
        for c in &inp.channels {
            if let Some(&j) = owner.get(c.1.as_str())
                && j != k
            {
                return Err(format!(
                    "wire `{}` is recorded in both {} and {}: each wire of a run belongs in one log",
                    c.1, files[j].path, files[k].path
                ));
            }
            if wiring.channel(&c.1).is_none() {
                return Err(format!(
                    "{}: channel `{}` is not an output of the run's graph",
                    files[k].path, c.1
                ));
            }
            owner.insert(&c.1, k);
        }
    }
    let file = dart_framework::files::create_seekable(std::path::Path::new(out))
        .map_err(|e| format!("-o {out}: {e}"))?;
    let mut w = mcap::WriteOptions::new()
        .profile(if inputs[0].profile.is_empty() {
            "dart"
        } else {
            &inputs[0].profile
        })
        .library(concat!(
            "dart ",
            env!("CARGO_PKG_VERSION"),
            " (dart log merge)"
        ))
        .compression(Some(mcap::Compression::Lz4))
        .create(std::io::BufWriter::new(file))
        .map_err(|e| format!("{out}: {e}"))?;
    let err = |e: mcap::McapError| format!("{out}: {e}");
    // channels in wiring order; schemas shared by content
    let mut all: Vec<(usize, usize, usize)> = Vec::new(); // (wiring index, input, channel)
    for (k, inp) in inputs.iter().enumerate() {
        for (c, ch) in inp.channels.iter().enumerate() {
            all.push((wiring.channel(&ch.1).unwrap_or(usize::MAX), k, c));
        }
    }
    all.sort();
    let mut schema_ids: BTreeMap<(String, String, Vec<u8>), u16> = BTreeMap::new();
    // (input, old channel id) -> (new id, wiring index)
    let mut ids: BTreeMap<(usize, u16), (u16, usize)> = BTreeMap::new();
    for &(order, k, c) in &all {
        let ch = &inputs[k].channels[c];
        let schema = match inputs[k].schemas.get(&ch.2) {
            Some(s) => match schema_ids.get(s) {
                Some(id) => *id,
                None => {
                    let id = w.add_schema(&s.0, &s.1, &s.2).map_err(err)?;
                    schema_ids.insert(s.clone(), id);
                    id
                }
            },
            None => 0,
        };
        let id = w.add_channel(schema, &ch.1, &ch.3, &ch.4).map_err(err)?;
        ids.insert((k, ch.0), (id, order));
    }
    w.write_metadata(&Metadata {
        name: "dart".into(),
        metadata: meta.all.clone(),
    })
    .map_err(err)?;
    let mut order: Vec<(u64, usize, usize, usize)> = Vec::new(); // (log time, wiring, input, index)
    for (k, inp) in inputs.iter().enumerate() {
        for (i, (h, _)) in inp.messages.iter().enumerate() {
            let (_, o) = ids.get(&(k, h.channel_id)).ok_or_else(|| {
                format!(
                    "{}: message on undeclared channel {}",
                    files[k].path, h.channel_id
                )
            })?;
            order.push((h.log_time, *o, k, i));
        }
    }
    order.sort_by_key(|&(t, o, _, _)| (t, o)); // stable: keeps each wire's order
    for &(_, _, k, i) in &order {
        let (h, data) = &inputs[k].messages[i];
        let (id, _) = ids[&(k, h.channel_id)];
        let header = MessageHeader {
            channel_id: id,
            ..*h
        };
        w.write_to_known_channel(&header, data).map_err(err)?;
    }
    let mut copied: Vec<&(String, BTreeMap<String, String>)> = Vec::new();
    for inp in &inputs {
        for m in &inp.metadata {
            if m.0 != "dart" && m.0 != "dart.end" && !copied.contains(&m) {
                copied.push(m);
            }
        }
    }
    for m in copied {
        w.write_metadata(&Metadata {
            name: m.0.clone(),
            metadata: m.1.clone(),
        })
        .map_err(err)?;
    }
    w.write_metadata(&Metadata {
        name: "dart.end".into(),
        metadata: run_end(files, &inputs)?,
    })
    .map_err(err)?;
    w.finish().map_err(err)?;
    Ok(order.len() as u64)
}

/// The end record of the merged run (see the module doc).
fn run_end(files: &[LogFile], inputs: &[Input]) -> Result<BTreeMap<String, String>, String> {
    let mut ends = Vec::new();
    for (f, inp) in files.iter().zip(inputs) {
        let e = inp
            .metadata
            .iter()
            .find(|(n, _)| n == "dart.end")
            .map(|(_, m)| m)
            .ok_or_else(|| {
                format!(
                    "{}: no `dart.end` record: the recording did not finish",
                    f.path
                )
            })?;
        let tick: u64 = e
            .get("end_tick")
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| format!("{}: `dart.end` has no valid end_tick", f.path))?;
        let stopped = e.get("stopped").is_some_and(|s| s == "true");
        ends.push((stopped, tick, e));
    }
    let pick = if ends.iter().any(|e| e.0) {
        ends.iter().filter(|e| e.0).min_by_key(|e| e.1)
    } else {
        ends.iter().max_by_key(|e| e.1)
    };
    Ok(pick.map(|e| e.2.clone()).unwrap_or_default())
}
