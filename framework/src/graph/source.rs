//! Where graph files come from (the file system, or the files compiled into the
//! binary) and how byte offsets become `file:line:col`.

use super::limits::MAX_FILE_BYTES;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

/// A position in a graph file, 1-based line and column (in characters).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Loc {
    pub file: Arc<str>,
    pub line: usize,
    pub col: usize,
}

impl std::fmt::Display for Loc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.col)
    }
}

impl Loc {
    /// A location for values that come from the command line.
    pub fn command_line() -> Self {
        Self {
            file: Arc::from("<command line>"),
            line: 1,
            col: 1,
        }
    }
}

/// Line and column of a byte offset in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    LineIndex::new(text).line_col(offset)
}

/// Line and column of byte offsets in one text, each in O(log n): a file with tens of
/// thousands of values is located in linear time, however long its lines.
pub struct LineIndex<'t> {
    bytes: &'t [u8],
    /// Byte offset of the start of every line.
    line_starts: Vec<usize>,
    /// Characters before each block of [`Self::BLOCK`] bytes.
    chars_before: Vec<usize>,
}

impl<'t> LineIndex<'t> {
    const BLOCK: usize = 256;

    pub fn new(text: &'t str) -> Self {
        let bytes = text.as_bytes();
        let mut line_starts = vec![0];
        line_starts.extend(
            bytes
                .iter()
                .enumerate()
                .filter(|(_, b)| **b == b'\n')
                .map(|(i, _)| i + 1),
        );
        let mut chars_before = Vec::with_capacity(bytes.len() / Self::BLOCK + 1);
        let mut n = 0;
        for block in bytes.chunks(Self::BLOCK) {
            chars_before.push(n);
            n += block.iter().filter(|b| is_lead(**b)).count();
        }
        chars_before.push(n);
        Self {
            bytes,
            line_starts,
            chars_before,
        }
    }

    /// Characters in `text[..off]` (a UTF-8 lead byte starts each character).
    fn chars_to(&self, off: usize) -> usize {
        let block = off / Self::BLOCK;
        self.chars_before[block]
            + self.bytes[block * Self::BLOCK..off]
                .iter()
                .filter(|b| is_lead(**b))
                .count()
    }

    /// 1-based line and column (in characters) of byte `offset`.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let off = offset.min(self.bytes.len());
        let line = self.line_starts.partition_point(|&s| s <= off);
        let start = self.line_starts[line - 1];
        (line, self.chars_to(off) - self.chars_to(start) + 1)
    }
}

fn is_lead(b: u8) -> bool {
    b & 0xC0 != 0x80
}

/// Resolves graph file names (the graph itself and its `include`s).
pub trait GraphSource {
    /// Returns (display name, text) of `name`, which is relative to the including
    /// file `from` when given.
    fn load(&self, name: &str, from: Option<&str>) -> Result<(String, String), String>;
}

/// Files on disk; includes are relative to the including file. A name that does not
/// exist on disk falls back to `builtin` (the graphs compiled into the binary), if any.
/// Reads are bounded by [`MAX_FILE_BYTES`]: `/dev/zero` is an error, not a hang.
pub struct FsSource<'a> {
    pub builtin: Option<&'a dyn GraphSource>,
}

impl GraphSource for FsSource<'_> {
    fn load(&self, name: &str, from: Option<&str>) -> Result<(String, String), String> {
        let path = match from.map(Path::new).and_then(Path::parent) {
            Some(dir) if !Path::new(name).is_absolute() => normalize(&dir.join(name)),
            _ => normalize(Path::new(name)),
        };
        match read_bounded(&path) {
            Ok(text) => Ok((path.display().to_string(), text)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                match self.builtin.map(|b| b.load(name, None)) {
                    Some(Ok(found)) => Ok(found),
                    _ => Err(format!("cannot read `{}`: {e}", path.display())),
                }
            }
            Err(e) => Err(format!("cannot read `{}`: {e}", path.display())),
        }
    }
}

/// Reads at most [`MAX_FILE_BYTES`] (one byte more tells that the file is larger),
/// through [`crate::files`]: a directory or a FIFO without writer is an error too.
fn read_bounded(path: &Path) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind};
    let bytes = crate::files::read_bounded(path, MAX_FILE_BYTES, "a graph file")?;
    String::from_utf8(bytes).map_err(|e| {
        Error::new(
            ErrorKind::InvalidData,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// `a/./b/../c.ron` -> `a/c.ron` (lexically), so that one file has one name: a file
/// included twice under two spellings is still merged once.
fn normalize(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir
                if matches!(out.components().next_back(), Some(Component::Normal(_))) =>
            {
                out.pop();
            }
            other => out.push(other),
        }
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}

/// Graph files held in memory, by name (the built-in graphs, logs, tests).
pub struct MemSource {
    pub files: Vec<(String, String)>,
}

impl GraphSource for MemSource {
    fn load(&self, name: &str, _from: Option<&str>) -> Result<(String, String), String> {
        let base = name.rsplit('/').next().unwrap_or(name);
        self.files
            .iter()
            .find(|(n, _)| n == name || n == base || n.strip_suffix(".ron") == Some(base))
            .map(|(n, t)| (n.clone(), t.clone()))
            .ok_or_else(|| format!("no graph named `{name}`"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_normalized_lexically() {
        assert_eq!(normalize(Path::new("a/./b/../c.ron")), Path::new("a/c.ron"));
        assert_eq!(normalize(Path::new("../x/../y.ron")), Path::new("../y.ron"));
        assert_eq!(normalize(Path::new("/g/./h.ron")), Path::new("/g/h.ron"));
    }

    #[test]
    fn reads_are_bounded() {
        let e = read_bounded(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::FileTooLarge);
        assert!(e.to_string().contains("larger than 1 MiB"), "{e}");
    }

    #[test]
    fn line_col_counts_characters() {
        let t = "ab\n  é x";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 3), (2, 1));
        assert_eq!(line_col(t, 7), (2, 4)); // after 'é' (2 bytes)
        assert_eq!(line_col(t, 100), (2, 6)); // past the end: the end
    }

    /// The index agrees with counting from the start, across block boundaries and
    /// multi-byte characters.
    #[test]
    fn line_index_agrees_with_a_direct_count() {
        let mut t = String::new();
        for i in 0..300 {
            t.push_str(&"é".repeat(i % 7));
            t.push_str(&"x".repeat(i % 300));
            if i % 3 == 0 {
                t.push('\n');
            }
        }
        let idx = LineIndex::new(&t);
        for (off, _) in t.char_indices().step_by(13) {
            let before = &t[..off];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().unwrap().chars().count() + 1;
            assert_eq!(idx.line_col(off), (line, col), "at {off}");
        }
    }
}
