//! A graph error: a message and the `file:line:col` it refers to.

use super::Loc;

/// A graph error with the place it refers to.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct GraphError {
    pub loc: Option<Loc>,
    pub message: String,
}

impl std::fmt::Display for GraphError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.loc {
            Some(l) => write!(f, "{l}: error: {}", self.message),
            None => write!(f, "error: {}", self.message),
        }
    }
}

impl GraphError {
    pub fn at(loc: &Loc, message: impl Into<String>) -> Self {
        Self {
            loc: Some(loc.clone()),
            message: message.into(),
        }
    }

    /// An error at `loc` when known (the top-level file has no including entry).
    pub fn maybe_at(loc: Option<&Loc>, message: impl Into<String>) -> Self {
        Self {
            loc: loc.cloned(),
            message: message.into(),
        }
    }
}
