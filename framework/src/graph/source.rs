//! Where graph files come from (the file system, or the files compiled into the
//! binary) and how byte offsets become `file:line:col`.

use std::path::{Path, PathBuf};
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
    let offset = offset.min(text.len());
    let before = &text[..text.floor_char_boundary(offset)];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Resolves graph file names (the graph itself and its `include`s).
pub trait GraphSource {
    /// Returns (display name, text) of `name`, which is relative to the including
    /// file `from` when given.
    fn load(&self, name: &str, from: Option<&str>) -> Result<(String, String), String>;
}

/// Files on disk; includes are relative to the including file. A name not found on
/// disk falls back to `builtin` (the graphs compiled into the binary), if any.
pub struct FsSource<'a> {
    pub builtin: Option<&'a dyn GraphSource>,
}

impl GraphSource for FsSource<'_> {
    fn load(&self, name: &str, from: Option<&str>) -> Result<(String, String), String> {
        let path = match from.map(Path::new).and_then(Path::parent) {
            Some(dir) if !Path::new(name).is_absolute() => dir.join(name),
            _ => PathBuf::from(name),
        };
        match std::fs::read_to_string(&path) {
            Ok(text) => Ok((path.display().to_string(), text)),
            Err(e) => match self.builtin.map(|b| b.load(name, None)) {
                Some(Ok(found)) => Ok(found),
                _ => Err(format!("cannot read `{}`: {e}", path.display())),
            },
        }
    }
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
    fn line_col_counts_characters() {
        let t = "ab\n  é x";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 3), (2, 1));
        assert_eq!(line_col(t, 7), (2, 4)); // after 'é' (2 bytes)
    }
}
