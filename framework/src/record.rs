//! Record and replay (DESIGN.md §2 "Record and replay").
//!
//! A log is one MCAP file: a channel per recorded wire (`block.port`, CDR encoding,
//! a `ros2msg` schema `dart_msgs/msg/TYPE` with its nested types, so that the ROS 2
//! tool chain, Foxglove and PlotJuggler decode and plot it; logs written before the
//! schemas were nested have the same bytes under a flat schema, and replay alike), every
//! publication with its tick (log time = tick in ns, exactly invertible), and a
//! `dart` metadata record holding the merged graph text, seed and base rate, a
//! `dart.platform` record with the machine it ran on ([`Platform`]: architecture, CPU
//! features, the libraries of non-portable blocks), and a `dart.end` record with the
//! tick and reason the run ended.
//!
//! Replay rebuilds the graph from the log, feeds the recorded outputs of the source
//! blocks back at their ticks, re-executes in lockstep and compares every other
//! recorded publication bit for bit. On a platform that differs from the log's, it also
//! feeds the recorded outputs of the blocks whose spec says they are not portable
//! (docs/determinism.md), and says so, instead of reporting a divergence that is the
//! machine's and not the code's.

pub mod raw;

use crate::exec::{Injection, Observer, RunEnd, Runtime, Wiring};
use crate::graph::{self, Graph, GraphError, MemSource, Override};
use crate::msg::AnySlot;
pub use crate::platform::Platform;
use crate::registry::Registry;
use crate::time::{Tick, TimeBase};
use std::collections::{BTreeMap, VecDeque};
use std::io::{BufWriter, Seek, Write};

/// Why recording or reading a log failed.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a readable DART log: {message}")]
    Corrupt { path: String, message: String },
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Graph(String),
}

/// Writes publications of selected channels to an MCAP file.
pub struct McapRecorder<W: Write + Seek> {
    writer: Option<mcap::Writer<W>>,
    /// Runtime channel -> (mcap channel id, sequence counter)
    map: Vec<Option<(u16, u32)>>,
    time: TimeBase,
    buf: Vec<u8>,
    error: Option<mcap::McapError>,
    pub messages: u64,
    /// Written as the `dart.platform` record when the log is finished.
    platform: Platform,
}

impl McapRecorder<BufWriter<std::fs::File>> {
    /// Creates `path` and records the outputs of `graph` listed in `wires`
    /// (`block.port`; all outputs when empty; source outputs are always included).
    pub fn create(
        path: &str,
        graph: &Graph,
        seed: u64,
        wires: &[String],
    ) -> Result<Self, LogError> {
        let file = std::fs::File::create(path).map_err(|source| LogError::Io {
            path: path.to_string(),
            source,
        })?;
        Self::new(BufWriter::new(file), graph, seed, wires)
    }
}

impl<W: Write + Seek> McapRecorder<W> {
    /// Records to `w`; channels are numbered by the graph's [`Wiring`], like every
    /// executor's.
    pub fn new(w: W, graph: &Graph, seed: u64, wires: &[String]) -> Result<Self, LogError> {
        let wiring = Wiring::new(graph);
        for name in wires {
            if wiring.channel(name).is_none() {
                return Err(LogError::Graph(format!(
                    "--wires: no output `{name}` in the graph"
                )));
            }
        }
        let sources = graph.sources();
        let keep = |c: usize| {
            let ch = &wiring.channels[c];
            wires.is_empty() || wires.contains(&ch.name) || sources.contains(&ch.block)
        };
        Self::new_channels(w, graph, seed, &keep)
    }

    /// Records to `w` the channels (by [`Wiring`] index) `keep` selects, and no other:
    /// one process of a multi-process run records its own publications
    /// (`dart launch --record-each`), the logs are merged by `dart log merge`.
    pub fn new_channels(
        w: W,
        graph: &Graph,
        seed: u64,
        keep: &dyn Fn(usize) -> bool,
    ) -> Result<Self, LogError> {
        let wiring = Wiring::new(graph);
        let mut writer = mcap::WriteOptions::new()
            .profile("dart")
            .library(concat!("dart ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4))
            .create(w)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut map = vec![None; wiring.len()];
        for (i, (c, slot)) in wiring.channels.iter().zip(map.iter_mut()).enumerate() {
            if !keep(i) {
                continue;
            }
            let block = &graph.blocks[c.block];
            let msg = c.msg;
            let schema = match schemas.get(msg.name) {
                Some(id) => *id,
                None => {
                    let (name, text) = (msg.ros2_name(), msg.schema());
                    let id = writer.add_schema(&name, "ros2msg", text.as_bytes())?;
                    schemas.insert(msg.name, id);
                    id
                }
            };
            let meta = BTreeMap::from([
                ("block".to_string(), block.name.clone()),
                ("kind".to_string(), block.kind.clone()),
                ("type".to_string(), msg.name.to_string()),
            ]);
            *slot = Some((writer.add_channel(schema, &c.name, "cdr", &meta)?, 0));
        }
        writer.write_metadata(&mcap::records::Metadata {
            name: "dart".into(),
            metadata: BTreeMap::from([
                ("graph".to_string(), graph.text.clone()),
                ("seed".to_string(), seed.to_string()),
                ("base_hz".to_string(), graph.time.base_hz.to_string()),
                ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ]),
        })?;
        Ok(Self {
            writer: Some(writer),
            map,
            time: graph.time,
            buf: Vec::with_capacity(1024),
            error: None,
            messages: 0,
            platform: Platform::current(),
        })
    }

    /// The platform written to the log (default [`Platform::current`]); the binary adds
    /// the libraries of its non-portable blocks.
    pub fn set_platform(&mut self, platform: Platform) {
        self.platform = platform;
    }

    /// Writes the end record and closes the file; returns the underlying writer.
    /// Reports any write error of the run.
    pub fn finish(&mut self, end: &RunEnd) -> Result<Option<W>, LogError> {
        if let Some(e) = self.error.take() {
            return Err(e.into());
        }
        let Some(mut w) = self.writer.take() else {
            return Ok(None);
        };
        w.write_metadata(&mcap::records::Metadata {
            name: "dart.platform".into(),
            metadata: self.platform.to_metadata(),
        })?;
        let reason = match end {
            RunEnd::Duration { .. } => "duration".to_string(),
            RunEnd::Stopped { reason, .. } => reason.clone(),
            RunEnd::Fault(f) => format!("fault: {f}"),
        };
        w.write_metadata(&mcap::records::Metadata {
            name: "dart.end".into(),
            metadata: BTreeMap::from([
                ("end_tick".to_string(), end.tick().to_string()),
                ("reason".to_string(), reason),
                (
                    "stopped".to_string(),
                    matches!(end, RunEnd::Stopped { .. } | RunEnd::Fault(_)).to_string(),
                ),
            ]),
        })?;
        w.finish()?;
        let mut inner = w.into_inner();
        inner.flush().map_err(|source| LogError::Io {
            path: "log".into(),
            source,
        })?;
        Ok(Some(inner))
    }
}

impl<W: Write + Seek> Observer for McapRecorder<W> {
    fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
        let (Some(Some((id, seq))), Some(w)) = (self.map.get_mut(channel), self.writer.as_mut())
        else {
            return;
        };
        self.buf.clear();
        slot.encode(&mut self.buf);
        let ns = self.time.nanos(tick);
        let header = mcap::records::MessageHeader {
            channel_id: *id,
            sequence: *seq,
            log_time: ns,
            publish_time: ns,
        };
        *seq = seq.wrapping_add(1);
        if let Err(e) = w.write_to_known_channel(&header, &self.buf) {
            self.error.get_or_insert(e);
        }
        self.messages += 1;
    }
}

/// One recorded publication.
#[derive(Clone, Debug)]
pub struct LogMessage {
    pub topic: usize,
    pub tick: Tick,
    pub bytes: Vec<u8>,
}

/// The decoded contents of a log.
#[derive(Clone, Debug)]
pub struct Log {
    pub graph_text: String,
    pub seed: u64,
    pub base_hz: u64,
    pub end_tick: Tick,
    pub end_reason: String,
    pub stopped: bool,
    /// The machine the log was recorded on (None in logs written before the
    /// `dart.platform` record existed).
    pub platform: Option<Platform>,
    /// Topic names (`block.port`) by index.
    pub topics: Vec<String>,
    pub messages: Vec<LogMessage>,
}

impl Log {
    pub fn read_file(path: &str) -> Result<Self, LogError> {
        let buf = std::fs::read(path).map_err(|source| LogError::Io {
            path: path.to_string(),
            source,
        })?;
        Self::parse(&buf).map_err(|message| LogError::Corrupt {
            path: path.to_string(),
            message,
        })
    }

    /// Parses a log held in memory; any damage is an error, never a panic.
    pub fn parse(buf: &[u8]) -> Result<Self, String> {
        use mcap::records::Record;
        let mut meta: Option<BTreeMap<String, String>> = None;
        let mut end: Option<BTreeMap<String, String>> = None;
        let mut platform: Option<BTreeMap<String, String>> = None;
        let mut topics = Vec::new();
        let mut ids: BTreeMap<u16, usize> = BTreeMap::new();
        let mut raw = Vec::new();
        let mut footer = false;
        prevalidate(buf)?;
        let limit = buf.len().saturating_mul(300).clamp(1 << 16, 256 << 20);
        let opts = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(limit)
            .with_prevalidate_chunk_crcs(true);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(opts);
        let mut rest = buf;
        while let Some(event) = reader.next_event() {
            let event = event.map_err(|e| format!("{e} (truncated or damaged file?)"))?;
            let (opcode, data) = match event {
                mcap::sans_io::LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                    continue;
                }
                mcap::sans_io::LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            match mcap::parse_record(opcode, data).map_err(|e| format!("{e} (damaged record)"))? {
                Record::Metadata(m) if m.name == "dart" => meta = Some(m.metadata),
                Record::Metadata(m) if m.name == "dart.end" => end = Some(m.metadata),
                Record::Metadata(m) if m.name == "dart.platform" => platform = Some(m.metadata),
                // a channel is written twice (data section and summary), and a log
                // merged from several may declare one topic under two ids: each topic
                // once; one id for two topics is damage
                Record::Channel(c) => match ids.get(&c.id) {
                    Some(&t) if topics[t] == c.topic => {}
                    Some(&t) => {
                        return Err(format!(
                            "channel id {} is declared as `{}` and as `{}` (damaged log)",
                            c.id, topics[t], c.topic
                        ));
                    }
                    None => {
                        let t = topics
                            .iter()
                            .position(|t| *t == c.topic)
                            .unwrap_or_else(|| {
                                topics.push(c.topic.clone());
                                topics.len() - 1
                            });
                        ids.insert(c.id, t);
                    }
                },
                Record::Message { header, data } => raw.push((header, data.into_owned())),
                Record::Footer(_) => footer = true,
                _ => {}
            }
        }
        if !footer {
            return Err("the file ends without an MCAP footer (truncated?)".into());
        }
        let meta = meta.ok_or("no `dart` metadata record: not written by `dart run --record`")?;
        let end = end.ok_or("no `dart.end` record: the recording did not finish")?;
        let get = |m: &BTreeMap<String, String>, k: &str| -> Result<String, String> {
            m.get(k).cloned().ok_or(format!("metadata `{k}` missing"))
        };
        let num = |m: &BTreeMap<String, String>, k: &str| -> Result<u64, String> {
            get(m, k)?
                .parse::<u64>()
                .map_err(|e| format!("metadata `{k}`: {e}"))
        };
        let base_hz = num(&meta, "base_hz")?;
        let time =
            TimeBase::new(base_hz).map_err(|e| format!("metadata base_hz {base_hz}: {e}"))?;
        let mut messages = Vec::with_capacity(raw.len());
        for (h, data) in raw {
            let topic = *ids
                .get(&h.channel_id)
                .ok_or(format!("message on undeclared channel {}", h.channel_id))?;
            messages.push(LogMessage {
                topic,
                tick: time.tick_from_nanos(h.log_time),
                bytes: data,
            });
        }
        messages.sort_by_key(|m| m.tick); // stable: keeps publication order within a tick
        Ok(Self {
            graph_text: get(&meta, "graph")?,
            seed: num(&meta, "seed")?,
            base_hz,
            end_tick: num(&end, "end_tick")?,
            end_reason: get(&end, "reason")?,
            stopped: get(&end, "stopped")? == "true",
            platform: platform.as_ref().map(Platform::from_metadata).transpose()?,
            topics,
            messages,
        })
    }
}

/// Walks the top-level MCAP records and checks every length against the file and
/// every chunk's declared uncompressed size against a sane bound, so that a damaged
/// length field becomes an error instead of a huge allocation in the reader.
fn prevalidate(buf: &[u8]) -> Result<(), String> {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    const MAX_CHUNK: u64 = 256 << 20;
    let body = buf
        .strip_prefix(MAGIC)
        .ok_or("missing MCAP magic: not an MCAP file")?;
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        b.get(at..at + 8)
            .and_then(|s| s.try_into().ok())
            .map(u64::from_le_bytes)
    };
    let mut pos = 0usize;
    while pos < body.len() {
        if body.len() - pos == MAGIC.len() && &body[pos..] == MAGIC {
            return Ok(());
        }
        let op = body[pos];
        let len = u64_at(body, pos + 1).ok_or("truncated record header")?;
        let start = pos + 9;
        let remaining = (body.len() - start.min(body.len())) as u64;
        if len > remaining {
            return Err(format!(
                "record at byte {} claims {len} bytes, only {remaining} left (truncated or damaged)",
                pos + MAGIC.len()
            ));
        }
        if op == 0x06 {
            // chunk: start u64, end u64, uncompressed_size u64, ...
            let size = u64_at(body, start + 16).ok_or("truncated chunk header")?;
            if size > MAX_CHUNK || size > len.saturating_mul(300).max(1 << 16) {
                return Err(format!(
                    "chunk at byte {} declares an implausible size {size}",
                    pos + MAGIC.len()
                ));
            }
        }
        pos = start + len as usize;
    }
    Err("the file ends without the closing MCAP magic (truncated?)".into())
}

/// The first difference between a recorded and a replayed run.
#[derive(Clone, Debug)]
pub struct Divergence {
    pub tick: Tick,
    pub block: String,
    pub port: String,
    pub expected: Option<Vec<(String, String)>>,
    pub actual: Option<Vec<(String, String)>>,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "tick {} block {} port {}",
            self.tick, self.block, self.port
        )?;
        match (&self.expected, &self.actual) {
            (Some(e), Some(a)) => {
                for ((name, ev), (_, av)) in e.iter().zip(a) {
                    if ev != av {
                        writeln!(f, "  {name}: expected {ev}, actual {av}")?;
                    }
                }
                Ok(())
            }
            (Some(e), None) => {
                writeln!(f, "  expected a publication, none happened; expected:")?;
                e.iter().try_for_each(|(n, v)| writeln!(f, "    {n} = {v}"))
            }
            (None, Some(a)) => {
                writeln!(
                    f,
                    "  unexpected publication (none recorded at this tick); actual:"
                )?;
                a.iter().try_for_each(|(n, v)| writeln!(f, "    {n} = {v}"))
            }
            (None, None) => Ok(()),
        }
    }
}

/// What a replay found.
#[derive(Debug)]
pub struct ReplayReport {
    pub compared: u64,
    pub fed: u64,
    pub end: RunEnd,
    pub divergence: Option<Divergence>,
    /// How the log's platform differs from this one ([`Platform::differences`]; empty
    /// when the same, or when the log has no platform record).
    pub platform_differences: Vec<String>,
    /// On a different platform: the non-portable blocks (with outputs), in graph order.
    pub not_portable: Vec<NotPortable>,
}

/// A block whose spec says it is not portable, on a replay on another platform.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NotPortable {
    pub block: String,
    pub kind: String,
    /// Its recorded outputs were fed instead of re-executing it; false when the log
    /// lacks some of its outputs (then it ran and was compared like any other block).
    pub fed: bool,
}

/// Expected publications of one channel: (tick, CDR bytes).
type Expected = VecDeque<(Tick, Vec<u8>)>;
/// (tick, channel, expected bytes, actual bytes) of a divergence.
type Found = (Tick, usize, Option<Vec<u8>>, Option<Vec<u8>>);

struct Comparator {
    /// Per runtime channel: expected (tick, bytes), or None when not compared.
    expected: Vec<Option<Expected>>,
    first: Option<Found>,
    compared: u64,
    buf: Vec<u8>,
}

impl Comparator {
    fn note(&mut self, tick: Tick, ch: usize, exp: Option<Vec<u8>>, act: Option<Vec<u8>>) {
        if self.first.as_ref().is_none_or(|f| tick < f.0) {
            self.first = Some((tick, ch, exp, act));
        }
    }

    /// Records missing publications on every channel up to and including `upto`.
    fn flush_missing(&mut self, upto: Tick) {
        for ch in 0..self.expected.len() {
            while let Some(q) = self.expected[ch].as_mut() {
                match q.front() {
                    Some((t, _)) if *t <= upto => {
                        let (t, b) = q.pop_front().unwrap_or_default();
                        self.note(t, ch, Some(b), None);
                    }
                    _ => break,
                }
            }
        }
    }
}

impl Observer for Comparator {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let Some(Some(q)) = self.expected.get_mut(ch) else {
            return;
        };
        self.buf.clear();
        slot.encode(&mut self.buf);
        let mut missing = Vec::new();
        while q.front().is_some_and(|(t, _)| *t < tick) {
            missing.extend(q.pop_front());
        }
        let outcome = match q.front() {
            Some((t, b)) if *t == tick => {
                let same = *b == self.buf;
                let exp = q.pop_front().map(|(_, b)| b);
                (!same).then_some(exp)
            }
            _ => Some(None),
        };
        self.compared += 1;
        for (t, b) in missing {
            self.note(t, ch, Some(b), None);
        }
        if let Some(exp) = outcome {
            let act = Some(self.buf.clone());
            self.note(tick, ch, exp, act);
        }
    }
}

fn describe(rt: &Runtime, ch: usize, bytes: &[u8]) -> Vec<(String, String)> {
    let (b, p) = rt.channel_owner(ch);
    let mut slot = rt.graph.blocks[b].spec.outputs[p].msg.new_slot();
    match slot.decode(bytes) {
        Ok(()) => slot
            .leaves()
            .into_iter()
            .map(|(n, v)| (n, v.to_string()))
            .collect(),
        Err(e) => vec![("<undecodable>".into(), e.to_string())],
    }
}

/// Replays a log on [`Platform::current`]: see [`replay_on`].
pub fn replay(
    log: &Log,
    registry: &Registry,
    overrides: &[Override],
    sources: &[String],
) -> Result<ReplayReport, LogError> {
    replay_on(log, registry, overrides, sources, &Platform::current())
}

/// Replays a log on platform `here`: sources (blocks without inputs, or those named in
/// `sources`) are fed from the log; so are, when the log's platform differs from
/// `here`, the blocks whose spec says they are not portable (if all their outputs were
/// recorded); every other recorded wire is compared bit for bit.
pub fn replay_on(
    log: &Log,
    registry: &Registry,
    overrides: &[Override],
    sources: &[String],
    here: &Platform,
) -> Result<ReplayReport, LogError> {
    let src = MemSource {
        files: vec![("<log>/graph.ron".into(), log.graph_text.clone())],
    };
    let graph =
        graph::load_checked(&src, "<log>/graph.ron", registry, overrides).map_err(|es| {
            LogError::Graph(
                es.iter()
                    .map(GraphError::to_string)
                    .collect::<Vec<_>>()
                    .join("\n"),
            )
        })?;
    let mut graph = graph;
    // a log recorded on a finer time base than the graph's own (a hardware-in-the-loop
    // drone runs on its mission's base): the same schedule in seconds, in the log's ticks
    if log.base_hz != graph.time.base_hz
        && log.base_hz.is_multiple_of(graph.time.base_hz)
        && let Ok(tb) = TimeBase::new(log.base_hz)
    {
        let scale = log.base_hz / graph.time.base_hz;
        graph.time = tb;
        for b in &mut graph.blocks {
            b.deadline_ticks *= scale;
        }
    }
    if graph.time.base_hz != log.base_hz {
        return Err(LogError::Graph(format!(
            "the graph's base rate {} Hz differs from the log's {} Hz",
            graph.time.base_hz, log.base_hz
        )));
    }
    let mut rt = Runtime::new(graph, log.seed).map_err(|e| LogError::Graph(e.to_string()))?;
    let mut feed: Vec<usize> = if sources.is_empty() {
        rt.graph.sources()
    } else {
        sources
            .iter()
            .map(|s| {
                rt.graph
                    .block(s)
                    .ok_or_else(|| LogError::Graph(format!("--sources: no block `{s}`")))
            })
            .collect::<Result<_, _>>()?
    };
    let platform_differences = log
        .platform
        .as_ref()
        .map(|p| p.differences(here))
        .unwrap_or_default();
    let mut not_portable = Vec::new();
    if !platform_differences.is_empty() {
        for (b, block) in rt.graph.blocks.iter().enumerate() {
            if block.spec.portable || block.spec.outputs.is_empty() || feed.contains(&b) {
                continue;
            }
            let fed = (0..block.spec.outputs.len())
                .all(|p| log.topics.contains(&rt.graph.output_name(b, p)));
            not_portable.push(NotPortable {
                block: block.name.clone(),
                kind: block.kind.clone(),
                fed,
            });
            if fed {
                feed.push(b);
            }
        }
    }
    let topic_channel: Vec<usize> = log
        .topics
        .iter()
        .map(|t| {
            rt.channel(t)
                .ok_or_else(|| LogError::Graph(format!("log wire `{t}` is not in the graph")))
        })
        .collect::<Result<_, _>>()?;
    let mut expected: Vec<Option<Expected>> = vec![None; rt.channel_count()];
    for &ch in &topic_channel {
        if !feed.contains(&rt.channel_owner(ch).0) {
            expected[ch] = Some(VecDeque::new());
        }
    }
    for &b in &feed {
        for p in 0..rt.graph.blocks[b].spec.outputs.len() {
            let name = rt.graph.output_name(b, p);
            if !log.topics.contains(&name) {
                return Err(LogError::Graph(format!(
                    "source output `{name}` was not recorded"
                )));
            }
        }
        rt.replace_with_feed(b);
    }
    let mut injections = Vec::new();
    for m in &log.messages {
        let ch = topic_channel[m.topic];
        match expected[ch].as_mut() {
            Some(q) => q.push_back((m.tick, m.bytes.clone())),
            None => injections.push(Injection {
                tick: m.tick,
                channel: ch,
                bytes: m.bytes.clone(),
            }),
        }
    }
    let fed = injections.len() as u64;
    rt.inject(injections);
    let mut cmp = Comparator {
        expected,
        first: None,
        compared: 0,
        buf: Vec::new(),
    };
    // a duration end is exclusive, a stop happened during its tick
    let until = if log.stopped {
        log.end_tick + 1
    } else {
        log.end_tick
    };
    let end = rt.run_until(until, &mut cmp);
    cmp.flush_missing(until.saturating_sub(1));
    if rt.injection_errors > 0 {
        return Err(LogError::Graph(format!(
            "{} recorded source samples did not decode as their wire's type",
            rt.injection_errors
        )));
    }
    let divergence = cmp.first.take().map(|(tick, ch, exp, act)| {
        let (b, p) = rt.channel_owner(ch);
        Divergence {
            tick,
            block: rt.graph.blocks[b].name.clone(),
            port: rt.graph.blocks[b].spec.outputs[p].name.to_string(),
            expected: exp.map(|e| describe(&rt, ch, &e)),
            actual: act.map(|a| describe(&rt, ch, &a)),
        }
    });
    Ok(ReplayReport {
        compared: cmp.compared,
        fed,
        end,
        divergence,
        platform_differences,
        not_portable,
    })
}
