//! Reading a graph file and its includes, depth first, each included file before the
//! file that includes it, and merging them in that order.
//!
//! A file is merged **once**, where it is first included: a second `include` of the
//! same file (the same resolved path) is skipped, so a base included by two files is
//! not applied twice (which would undo the first includer's overrides). Including a
//! file that is still being read is a cycle, an error. The number of files, of
//! `include` entries and of bytes read are bounded ([`super::limits`]).

use super::file::{FileCtx, Item, RawFile};
use super::limits::{MAX_FILE_BYTES, MAX_FILES, MAX_INCLUDE_ENTRIES, MAX_TOTAL_BYTES, mib};
use super::merge::{FileInfo, Merged, merge_file};
use super::{GraphError, GraphSource, Loc, placement};
use std::collections::HashMap;
use std::sync::Arc;

/// Loads a graph file and its includes and merges them. Problems are collected in
/// the result ([`Merged::errors`]); [`Merged::check`] reports them with its own.
pub fn load(source: &dyn GraphSource, name: &str) -> Merged {
    let mut l = Loader {
        source,
        merged: Merged::default(),
        stack: Vec::new(),
        done: HashMap::new(),
        entries: 0,
        bytes: 0,
    };
    l.file(name, None, None, None);
    l.merged
}

struct Loader<'s> {
    source: &'s dyn GraphSource,
    merged: Merged,
    /// Files being read (for cycles).
    stack: Vec<String>,
    /// Files already merged, by resolved name: index in `merged.files`.
    done: HashMap<String, usize>,
    entries: usize,
    bytes: u64,
}

impl Loader<'_> {
    fn fail(&mut self, at: Option<&Loc>, message: String) -> Option<usize> {
        self.merged.errors.push(GraphError::maybe_at(at, message));
        self.merged.incomplete = true;
        None
    }

    /// Reads, includes and merges `name` (included from `from` at `at`; `via` is the
    /// top-level file's include entry that led here). Returns the file's index.
    fn file(
        &mut self,
        name: &str,
        from: Option<&str>,
        at: Option<&Loc>,
        via: Option<&Loc>,
    ) -> Option<usize> {
        let (display, text) = match self.source.load(name, from) {
            Ok(found) => found,
            Err(m) => return self.fail(at, m),
        };
        if self.stack.contains(&display) {
            let chain = format!("{} -> {display}", self.stack.join(" -> "));
            return self.fail(at, format!("include cycle: {chain}"));
        }
        if let Some(&i) = self.done.get(&display) {
            return Some(i); // merged once, where first included
        }
        if self.done.len() + self.stack.len() >= MAX_FILES {
            return self.fail(
                at,
                format!("more than {MAX_FILES} files in one graph (`{display}` is one too many)"),
            );
        }
        if text.len() as u64 > MAX_FILE_BYTES {
            let m = format!(
                "`{display}` is larger than {}, the most a graph file may have",
                mib(MAX_FILE_BYTES)
            );
            return self.fail(at, m);
        }
        self.bytes += text.len() as u64;
        if self.bytes > MAX_TOTAL_BYTES {
            let m = format!(
                "the files of this graph are larger than {} together (at `{display}`)",
                mib(MAX_TOTAL_BYTES)
            );
            return self.fail(at, m);
        }
        let ctx = FileCtx::new(Arc::from(display.as_str()), &text);
        let opts = ron::Options::default()
            .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
        let raw: RawFile = match opts.from_str(&text) {
            Ok(raw) => raw,
            Err(e) => {
                let loc = Loc {
                    file: ctx.name.clone(),
                    line: e.span.start.line,
                    col: e.span.start.col,
                };
                return self.fail(Some(&loc), syntax_message(&e.code));
            }
        };
        self.stack.push(display.clone());
        let mut inherited: Option<Item> = None;
        for inc in &raw.include {
            let inc = match ctx.string(inc, "an include") {
                Ok(i) => i,
                Err(e) => {
                    self.merged.errors.push(e);
                    self.merged.incomplete = true;
                    continue;
                }
            };
            self.entries += 1;
            if self.entries > MAX_INCLUDE_ENTRIES {
                let m = format!(
                    "more than {MAX_INCLUDE_ENTRIES} includes in one graph (repeats counted)"
                );
                self.fail(Some(&inc.loc), m);
                break;
            }
            let via_here = via.unwrap_or(&inc.loc).clone();
            if let Some(i) = self.file(&inc.text, Some(&display), Some(&inc.loc), Some(&via_here))
                && let Some(p) = &self.merged.files[i].process
            {
                inherited = Some(p.clone());
            }
        }
        self.stack.pop();
        let own = match raw.process.map(|p| placement::process_name(&ctx, p)) {
            Some(Ok(p)) => Some(p),
            Some(Err(e)) => {
                self.merged.errors.push(e);
                None
            }
            None => None,
        };
        match raw.recorder.map(|p| placement::process_name(&ctx, p)) {
            Some(Ok(p)) => self.merged.recorder = Some(p),
            Some(Err(e)) => self.merged.errors.push(e),
            None => {}
        }
        let index = self.merged.files.len();
        self.merged.files.push(FileInfo {
            via: via.cloned(),
            process: own.or(inherited),
        });
        self.done.insert(display, index);
        // the last file merged is the top-level one
        self.merged.partial = raw.partial;
        merge_file(&ctx, &raw, index, &mut self.merged);
        Some(index)
    }
}

fn syntax_message(code: &ron::Error) -> String {
    match code {
        ron::Error::NoSuchStructField {
            expected, found, ..
        } => format!(
            "unknown field `{found}` (expected one of: {})",
            expected.join(", ")
        ),
        other => format!("syntax: {other}"),
    }
}
