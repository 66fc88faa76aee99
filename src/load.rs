//! Loading graphs for the commands (`dart run`, `dart sim`, `dart graph`, ...): the
//! binary's registry, the built-in graph files as fallback, and durations given in
//! seconds converted to ticks of a graph's time base.

use crate::error::Error;
use dart_framework::graph::{FsSource, MemSource, Override};
use dart_framework::registry::RegistryError;
use dart_framework::{Graph, Registry, Tick, TimeBase};

/// Every block kind of the binary: the flight code (`dart-blocks`, `dart-vision`) and
/// the simulator (`dart-sim`), which is kept apart from what flies; and every driver
/// kind (`dart-drivers`). Checked ([`Registry::build`], [`Registry::with_drivers`]) on
/// every start: a spec whose port list is out of order stops the binary before
/// anything runs.
pub fn registry() -> Result<Registry, RegistryError> {
    Registry::build(&[&dart_blocks::all(), &dart_vision::all(), &dart_sim::all()])?
        .with_drivers(&[&dart_drivers::all()])
}

/// The graph files compiled into the binary (`graphs/files/`).
pub fn builtin_graphs() -> MemSource {
    MemSource {
        files: dart_graphs::FILES
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
    }
}

/// Loads and checks a graph file (falling back to a built-in graph of that name).
pub fn load_graph(path: &str, overrides: &[Override]) -> Result<Graph, Error> {
    let builtin = builtin_graphs();
    let src = FsSource {
        builtin: Some(&builtin),
    };
    Ok(dart_framework::graph::load_checked(
        &src,
        path,
        &registry()?,
        overrides,
    )?)
}

/// [`load_graph`] for a graph that is to run: a partial base (`partial: true`) is
/// refused too.
pub fn load_runnable(path: &str, overrides: &[Override]) -> Result<Graph, Error> {
    let builtin = builtin_graphs();
    let src = FsSource {
        builtin: Some(&builtin),
    };
    Ok(dart_framework::graph::load_runnable(
        &src,
        path,
        &registry()?,
        overrides,
    )?)
}

/// Ticks of a duration given on the command line as `--FLAG SECONDS`: a positive
/// number of seconds of at least one base tick (within [`TimeBase::ticks`]' range).
pub fn duration_ticks(time: &TimeBase, flag: &str, seconds: f64) -> Result<Tick, Error> {
    let shown = dart_framework::time::fmt_seconds(seconds);
    match time.ticks(seconds) {
        Ok(t) if t > 0 => Ok(t),
        Ok(_) => Err(Error::Input(format!(
            "--{flag} {shown}: shorter than one base tick (1/{} s)",
            time.base_hz
        ))),
        Err(e) => Err(Error::Input(format!("--{flag}: {e}"))),
    }
}

/// `--FLAG SECONDS` checked before a graph is loaded: finite and positive.
pub fn positive_seconds(flag: &str, seconds: f64) -> Result<f64, Error> {
    if seconds.is_finite() && seconds > 0.0 {
        Ok(seconds)
    } else {
        Err(Error::Input(format!(
            "--{flag} {}: must be a positive number of seconds",
            crate::error::num(seconds)
        )))
    }
}

/// A timeout flag: a positive number of seconds, at most a day (a `Duration` of 1e300 s
/// does not exist: it panicked).
pub fn timeout_seconds(flag: &str, seconds: f64) -> Result<std::time::Duration, Error> {
    positive_seconds(flag, seconds)?;
    if seconds > 86_400.0 {
        return Err(Error::Input(format!(
            "--{flag} {}: at most 86400 s (a day)",
            crate::error::num(seconds)
        )));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// Largest log file `dart replay` reads (1 GiB; a 47 s gate mission with every wire
/// recorded is 14 MB, a rendered mission adds about 0.2 MB of compressed frames a second).
pub const MAX_LOG_BYTES: u64 = 1 << 30;

/// Most bytes of messages a log may hold once decompressed (2 GiB): logs are replayed
/// from memory, and a compressed chunk of zeros is 250 times smaller than its content.
/// Summed from the chunks' declared sizes before anything is decompressed.
pub const MAX_LOG_CONTENT: u64 = 2 << 30;

/// Reads a log written by `--record`: at most [`MAX_LOG_BYTES`] and
/// [`MAX_LOG_CONTENT`], then parsed; a directory, a FIFO nobody writes to, an endless,
/// oversized or damaged file are input errors.
pub fn read_log(path: &str) -> Result<dart_framework::record::Log, Error> {
    let bytes =
        dart_framework::files::read_bounded(std::path::Path::new(path), MAX_LOG_BYTES, "a log")
            .map_err(|e| Error::Input(format!("{path}: {e}")))?;
    let content = log_content_bytes(&bytes);
    if content > MAX_LOG_CONTENT {
        return Err(Error::Input(format!(
            "{path}: its chunks hold {} MiB of messages, more than the {} MiB a log may hold \
             in memory (record fewer wires with --wires)",
            content >> 20,
            MAX_LOG_CONTENT >> 20
        )));
    }
    dart_framework::record::Log::parse(&bytes)
        .map_err(|m| Error::Input(format!("{path}: not a readable DART log: {m}")))
}

/// The bytes the records of an MCAP file take once read: the declared uncompressed
/// size of each chunk (opcode 0x06: start u64, end u64, uncompressed size u64, ...),
/// the length of every other record. Stops at the first malformed record (the parser
/// reports it).
fn log_content_bytes(buf: &[u8]) -> u64 {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let Some(body) = buf.strip_prefix(MAGIC) else {
        return 0;
    };
    let u64_at = |at: usize| -> Option<u64> {
        body.get(at..at.checked_add(8)?)
            .and_then(|s| s.try_into().ok())
            .map(u64::from_le_bytes)
    };
    let (mut pos, mut total) = (0usize, 0u64);
    while let (Some(&op), Some(len)) = (body.get(pos), u64_at(pos + 1)) {
        let size = if op == 0x06 {
            u64_at(pos + 9 + 16).unwrap_or(len)
        } else {
            len
        };
        match usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
        {
            Some(next) if next <= body.len() => pos = next,
            _ => break,
        }
        total = total.saturating_add(size);
    }
    total
}

/// This machine as the logs record it and replay compares it (docs/determinism.md):
/// architecture and CPU features, plus the libraries of the non-portable
/// `marker_detector` and how their math is computed.
pub fn platform() -> dart_framework::record::Platform {
    dart_vision::platform_libraries()
        .into_iter()
        .fold(dart_framework::record::Platform::current(), |p, (k, v)| {
            p.with(k, v)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_content_sums_declared_chunk_sizes() {
        let mut f = b"\x89MCAP0\r\n".to_vec();
        // a header record (op 0x01) of 3 bytes
        f.extend([0x01]);
        f.extend(3u64.to_le_bytes());
        f.extend([1, 2, 3]);
        // a chunk of 24 + 2 bytes that declares 5 GiB uncompressed
        f.extend([0x06]);
        f.extend(26u64.to_le_bytes());
        f.extend(0u64.to_le_bytes());
        f.extend(0u64.to_le_bytes());
        f.extend((5u64 << 30).to_le_bytes());
        f.extend([0, 0]);
        assert_eq!(log_content_bytes(&f), 3 + (5 << 30));
        // a record that claims more than the file holds ends the walk, uncounted
        f.extend([0x05]);
        f.extend(u64::MAX.to_le_bytes());
        assert_eq!(log_content_bytes(&f), 3 + (5 << 30));
        assert_eq!(log_content_bytes(b"not mcap"), 0);
    }
}
