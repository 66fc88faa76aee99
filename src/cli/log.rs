//! `dart log info | export | plot | merge`: look into MCAP logs written by
//! `dart run --record` / `dart sim --record` without replaying them.
//!
//! Every tool streams through the file's records ([`dart_framework::record::raw`]),
//! decodes each message with the type of its wire in the log's own graph (the `dart`
//! metadata record), so logs of every schema form read alike, and shows a progress bar
//! on long logs when stdout is a terminal.

mod export;
mod info;
mod merge;
mod plot;

use clap::{Args, Subcommand};
use dart::{Error, Exit};
use dart_framework::Graph;
use dart_framework::exec::Wiring;
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{LeafValue, MsgType};
use dart_framework::record::raw;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum LogCmd {
    /// Channels (type, message count, rate), duration, how the run ended, graph, seed,
    /// and every metadata record (the platform and CPU features it was recorded on).
    Info(InfoArgs),
    /// One CSV file per channel, `DIR/block.port.csv`: columns `tick,time_s` and the
    /// port's leaves `port.field` (as `dart block` reads them); byte buffers as hex.
    Export(ExportArgs),
    /// Plot fields against logical time into a PNG: `plant.state.p_fixed.y` (one leaf)
    /// or `plant.state.p_fixed` (all leaves under it).
    Plot(PlotArgs),
    /// Merge the logs of one run (one per process) into one log ordered by (tick,
    /// channel): they must hold the same graph, seed and base rate, each wire in one.
    Merge(MergeArgs),
}

#[derive(Args)]
pub struct InfoArgs {
    /// A log written by `dart run --record` or `dart sim --record`.
    pub log: String,
    /// Also print the log's graph file (RON).
    #[arg(long)]
    pub graph: bool,
}

#[derive(Args)]
pub struct ExportArgs {
    /// A log written by `dart run --record` or `dart sim --record`.
    pub log: String,
    /// Directory to write the CSV files into (created if needed).
    #[arg(long, value_name = "DIR")]
    pub csv: PathBuf,
    /// Comma-separated channels to export (`block.port`; default: all).
    #[arg(long, value_delimiter = ',')]
    pub wires: Vec<String>,
}

#[derive(Args)]
pub struct PlotArgs {
    /// A log written by `dart run --record` or `dart sim --record`.
    pub log: String,
    /// Fields, `block.port.leaf` or a prefix of leaves (`plant.state.p_fixed`).
    #[arg(required = true, value_name = "FIELD")]
    pub fields: Vec<String>,
    /// The PNG to write.
    #[arg(short = 'o', long = "output", value_name = "FILE.png")]
    pub output: PathBuf,
}

#[derive(Args)]
pub struct MergeArgs {
    /// The logs of one run (at least one).
    #[arg(required = true, value_name = "LOG")]
    pub logs: Vec<String>,
    /// The merged log to write.
    #[arg(short = 'o', long = "output", value_name = "OUT.mcap")]
    pub output: String,
}

pub fn log(cmd: LogCmd) -> Result<Exit, Error> {
    match cmd {
        LogCmd::Info(a) => info::info(&a),
        LogCmd::Export(a) => export::export(&a),
        LogCmd::Plot(a) => plot::plot(&a),
        LogCmd::Merge(a) => merge::merge(&a),
    }
}

/// A log file read into memory.
pub struct LogFile {
    pub path: String,
    pub buf: Vec<u8>,
}

impl LogFile {
    /// Reads at most [`dart::load::MAX_LOG_BYTES`] (a directory, a FIFO nobody writes
    /// to, an endless file are errors); the tools then stream through its records.
    pub fn read(path: &str) -> Result<Self, String> {
        let buf = dart_framework::files::read_bounded(
            std::path::Path::new(path),
            dart::load::MAX_LOG_BYTES,
            "a log",
        )
        .map_err(|e| format!("{path}: {e}"))?;
        Ok(Self {
            path: path.to_string(),
            buf,
        })
    }

    /// The records, in file order; errors name the file.
    pub fn records(&self) -> Result<Records<'_>, String> {
        let inner = raw::records(&self.buf)
            .map_err(|e| format!("{}: not a readable MCAP log: {e}", self.path))?;
        Ok(Records {
            inner,
            path: &self.path,
        })
    }

    /// The first metadata record named `name`.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>, String> {
        for r in self.records()? {
            if let Record::Metadata(m) = r?
                && m.name == name
            {
                return Ok(Some(m.metadata));
            }
        }
        Ok(None)
    }

    /// The `dart` record: graph text, seed, base rate.
    pub fn dart(&self) -> Result<DartMeta, String> {
        let m = self.metadata("dart")?.ok_or_else(|| {
            format!(
                "{}: no `dart` metadata record: not written by `dart run --record`",
                self.path
            )
        })?;
        let get = |k: &str| {
            m.get(k)
                .cloned()
                .ok_or_else(|| format!("{}: metadata `dart` lacks `{k}`", self.path))
        };
        let num = |k: &str| -> Result<u64, String> {
            get(k)?
                .parse()
                .map_err(|e| format!("{}: metadata `dart` `{k}`: {e}", self.path))
        };
        Ok(DartMeta {
            graph: get("graph")?,
            seed: num("seed")?,
            base_hz: num("base_hz")?,
            all: m.clone(),
        })
    }

    /// A progress bar over the file's bytes, shown when stdout is a terminal and the
    /// log is long enough to wait for (16 MB and more).
    pub fn progress(&self, what: &str) -> Progress {
        const LONG: usize = 16 << 20;
        if self.buf.len() < LONG || !std::io::stdout().is_terminal() {
            return Progress(None);
        }
        let b = indicatif::ProgressBar::new(self.buf.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{{spinner}} {what} {} {{bytes}}/{{total_bytes}} {{wide_bar}} {{eta}}",
                self.path
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Progress(Some(b))
    }
}

/// The records of a [`LogFile`]; errors name the file.
pub struct Records<'a> {
    inner: raw::Records<'a>,
    path: &'a str,
}

impl Records<'_> {
    /// Bytes of the file read so far.
    pub fn consumed(&self) -> u64 {
        self.inner.consumed as u64
    }
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, String>;
    fn next(&mut self) -> Option<Self::Item> {
        self.inner
            .next()
            .map(|r| r.map_err(|e| format!("{}: {e}", self.path)))
    }
}

/// A progress bar, or nothing (short log, or stdout not a terminal).
pub struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    pub fn set(&self, bytes: u64) {
        if let Some(b) = &self.0 {
            b.set_position(bytes);
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}

/// The contents of a log's `dart` metadata record.
pub struct DartMeta {
    pub graph: String,
    pub seed: u64,
    pub base_hz: u64,
    pub all: BTreeMap<String, String>,
}

impl DartMeta {
    /// The log's graph, checked against this binary's registry, and its wiring (the
    /// channel numbers every executor uses).
    pub fn load(&self, path: &str) -> Result<(Graph, Wiring), String> {
        let src = MemSource {
            files: vec![("<log>/graph.ron".into(), self.graph.clone())],
        };
        let reg = dart::registry().map_err(|e| e.to_string())?;
        let g = graph::load_checked(&src, "<log>/graph.ron", &reg, &[]).map_err(|es| {
            format!(
                "{path}: the log's graph does not load in this binary:\n{}",
                dart::error::join_graph_errors(&es)
            )
        })?;
        if g.time.base_hz != self.base_hz {
            return Err(format!(
                "{path}: the graph's base rate {} Hz differs from the log's {} Hz",
                g.time.base_hz, self.base_hz
            ));
        }
        let w = Wiring::new(&g);
        Ok((g, w))
    }
}

/// Decodes the messages of a log's channels into their leaves: MCAP channel id ->
/// (topic, type of the wire).
pub struct Decoders {
    by_id: BTreeMap<u16, (String, MsgType)>,
}

impl Decoders {
    pub fn new() -> Self {
        Self {
            by_id: BTreeMap::new(),
        }
    }

    /// Registers an MCAP channel record; its topic must be an output of the graph.
    pub fn channel(
        &mut self,
        path: &str,
        w: &Wiring,
        id: u16,
        topic: &str,
    ) -> Result<(String, MsgType), String> {
        let ch = w.channel(topic).ok_or_else(|| {
            format!("{path}: channel `{topic}` is not an output of the log's graph")
        })?;
        let v = (topic.to_string(), w.channels[ch].msg);
        self.by_id.insert(id, v.clone());
        Ok(v)
    }

    pub fn get(&self, id: u16) -> Option<&(String, MsgType)> {
        self.by_id.get(&id)
    }
}

/// Decodes one payload of type `msg`: its dotted leaves and values.
pub fn decode(msg: MsgType, bytes: &[u8]) -> Result<Vec<(String, LeafValue)>, String> {
    let mut slot = msg.new_slot();
    slot.decode(bytes).map_err(|e| e.to_string())?;
    Ok(slot.leaves())
}

/// A leaf as a CSV cell: floats in Rust's shortest form that reads back to the same bits,
/// with an exponent when very small or large (`1e-18`, `NaN`, `inf`), integers exactly, booleans
/// as 1 / 0, byte buffers as lowercase hex, two digits per byte.
pub fn cell(v: &LeafValue) -> String {
    match v {
        LeafValue::Float(x) => format!("{x:?}"),
        LeafValue::Int(i) => i.to_string(),
        LeafValue::Bool(b) => u8::from(*b).to_string(),
        LeafValue::Bytes(b) => {
            let mut s = String::with_capacity(2 * b.len());
            for x in b {
                s.push_str(&format!("{x:02x}"));
            }
            s
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_read_back_exactly() {
        for x in [0.1, -0.0, 1e-300, f64::MAX, 5e-324, 1.0 / 3.0, -2.5e17] {
            let c = cell(&LeafValue::Float(x));
            let back: f64 = c.parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{c}");
        }
        assert_eq!(cell(&LeafValue::Float(f64::NAN)), "NaN");
        assert_eq!(cell(&LeafValue::Float(f64::NEG_INFINITY)), "-inf");
        assert_eq!(
            cell(&LeafValue::Int(u64::MAX.into())),
            "18446744073709551615"
        );
        assert_eq!(cell(&LeafValue::Bool(true)), "1");
        assert_eq!(
            cell(&LeafValue::Bytes(vec![0x0f, 0xe0, 0, 0xff])),
            "0fe000ff"
        );
    }
}
