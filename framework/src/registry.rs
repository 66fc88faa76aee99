//! The block registry compiled into the binary: every kind with its ports,
//! parameters and allowed rates. `dart blocks` prints it.

use crate::block::BlockSpec;

/// Block kinds by name, in a stable (sorted) order.
#[derive(Clone, Default)]
pub struct Registry {
    specs: Vec<BlockSpec>,
}

/// Most inputs a block may declare (the executor builds its input table on the stack).
pub const MAX_INPUTS: usize = 16;

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds kinds; a later kind with the same name replaces an earlier one.
    pub fn with(mut self, specs: &[BlockSpec]) -> Self {
        for s in specs {
            self.specs.retain(|o| o.kind != s.kind);
            self.specs.push(*s);
        }
        self.specs.sort_by(|a, b| a.kind.cmp(b.kind));
        self
    }

    pub fn get(&self, kind: &str) -> Option<&BlockSpec> {
        self.specs.iter().find(|s| s.kind == kind)
    }

    pub fn iter(&self) -> impl Iterator<Item = &BlockSpec> {
        self.specs.iter()
    }

    /// Kinds whose name is close to `kind`, for "did you mean" hints.
    pub fn suggest(&self, kind: &str) -> Option<&'static str> {
        closest(kind, self.specs.iter().map(|s| s.kind))
    }

    /// Internal consistency of every spec: unique port and parameter names, at most
    /// [`MAX_INPUTS`] inputs, default rate allowed, defaults valid. Run by tests.
    pub fn self_check(&self) -> Result<(), String> {
        for s in &self.specs {
            let dup = |names: Vec<&str>| {
                let mut n = names.clone();
                n.sort_unstable();
                n.windows(2)
                    .find(|w| w[0] == w[1])
                    .map(|w| w[0].to_string())
            };
            if let Some(d) = dup(s.inputs.iter().chain(s.outputs).map(|p| p.name).collect()) {
                return Err(format!("{}: duplicate port `{d}`", s.kind));
            }
            if let Some(d) = dup(s.params.iter().map(|p| p.name).collect()) {
                return Err(format!("{}: duplicate parameter `{d}`", s.kind));
            }
            if s.inputs.len() > MAX_INPUTS {
                return Err(format!("{}: more than {MAX_INPUTS} inputs", s.kind));
            }
            if s.outputs.len() > 64 {
                return Err(format!("{}: more than 64 outputs", s.kind));
            }
            if !s.rates.allows(s.default_rate) {
                return Err(format!("{}: default rate not allowed", s.kind));
            }
            for p in s.params {
                if let Some(d) = p.default {
                    crate::param::validate(p, d).map_err(|e| format!("{}: default {e}", s.kind))?;
                }
            }
        }
        Ok(())
    }
}

/// The candidate with the smallest edit distance, if reasonably close.
pub fn closest<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::levenshtein(word, c), c))
        .filter(|(d, c)| *d <= (c.len().max(word.len()) / 3).max(1))
        .min()
        .map(|(_, c)| c)
}
