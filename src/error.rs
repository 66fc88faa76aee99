//! What a `dart` command answers: an [`Exit`] status on success or a negative verdict,
//! an [`Error`] otherwise, each with its exit status.
//!
//! | status | meaning |
//! |---|---|
//! | 0 | success: the graphs check, the replay is bit-identical, the mission completed, the run ended at its duration, its mission's end or Ctrl-C |
//! | 1 | a negative verdict: `graph check` found errors or a missed deadline (`--rta`), `replay` diverged, the simulated mission did not complete, `devices` found a device not ok |
//! | 2 | usage or input error: a bad option, a file that cannot be read or is not valid, a graph that does not load, a device a driver cannot open, an output that cannot be created; nothing ran |
//! | 3 | `run --strict`: the real-time run was not reproducible |
//! | 4 | the run started and failed: a block or port fault, an output (log, video, report) that could not be written |
//!
//! Clap's own usage errors exit with 2 too; `--help` and `--version` with 0.

use dart_framework::GraphError;
use std::process::ExitCode;

/// The exit status of a command that ran to its answer (the table of the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Exit {
    /// 0: the answer is yes.
    Ok = 0,
    /// 1: the answer is no (check errors, a divergence, a mission not completed).
    Negative = 1,
    /// 3: `--strict` and the real-time run was not reproducible.
    NotReproducible = 3,
}

impl From<Exit> for ExitCode {
    fn from(e: Exit) -> Self {
        ExitCode::from(e as u8)
    }
}

/// Why a command could not give its answer.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A bad option or input (exit 2); the message names the flag or file.
    #[error("{0}")]
    Input(String),
    /// Errors of a graph file (exit 2), each `FILE:LINE:COL: error: ...`.
    #[error("{}", join_graph_errors(.0))]
    Graph(Vec<GraphError>),
    /// Graph errors already joined into lines (exit 2), as `dart replay` gets them.
    #[error("{0}")]
    GraphText(String),
    /// The run started and failed (exit 4): a fault, or an output it could not write.
    #[error("{0}")]
    Run(String),
}

/// Exit status of an [`Error`] (the table of the module doc).
pub const INPUT_ERROR: u8 = 2;
/// Exit status of [`Error::Run`].
pub const RUN_FAILED: u8 = 4;

impl Error {
    /// The exit status (2 or 4).
    pub fn status(&self) -> u8 {
        match self {
            Self::Input(_) | Self::Graph(_) | Self::GraphText(_) => INPUT_ERROR,
            Self::Run(_) => RUN_FAILED,
        }
    }

    /// What the user reads on stderr: `error: MESSAGE`, graph errors as they are
    /// (they carry their own `FILE:LINE:COL: error:`).
    pub fn report(&self) -> String {
        match self {
            Self::Graph(_) | Self::GraphText(_) => self.to_string(),
            _ => format!("error: {self}"),
        }
    }

    /// [`Error::Run`] from anything printable (a fault, an I/O error while running).
    pub fn run(e: impl std::fmt::Display) -> Self {
        Self::Run(e.to_string())
    }

    /// [`Error::Input`] from anything printable.
    pub fn input(e: impl std::fmt::Display) -> Self {
        Self::Input(e.to_string())
    }
}

impl From<String> for Error {
    fn from(s: String) -> Self {
        Self::Input(s)
    }
}

impl From<&str> for Error {
    fn from(s: &str) -> Self {
        Self::Input(s.to_string())
    }
}

impl From<Vec<GraphError>> for Error {
    fn from(es: Vec<GraphError>) -> Self {
        Self::Graph(es)
    }
}

impl From<dart_framework::registry::RegistryError> for Error {
    fn from(e: dart_framework::registry::RegistryError) -> Self {
        Self::Input(e.to_string())
    }
}

/// A number as a message shows it: `1e308`, not its 309 digits.
pub fn num(v: f64) -> String {
    dart_framework::time::fmt_seconds(v)
}

/// One graph error per line.
pub fn join_graph_errors(es: &[GraphError]) -> String {
    es.iter()
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_and_reports_follow_the_table() {
        assert_eq!(Exit::Ok as u8, 0);
        assert_eq!(Exit::Negative as u8, 1);
        assert_eq!(Exit::NotReproducible as u8, 3);
        let e = Error::from("--speed -1 must be positive");
        assert_eq!(e.status(), 2);
        assert_eq!(e.report(), "error: --speed -1 must be positive");
        let g = Error::Graph(vec![GraphError {
            loc: None,
            message: "no blocks".into(),
        }]);
        assert_eq!(g.status(), 2);
        assert_eq!(g.report(), "error: no blocks");
        assert_eq!(Error::run("block `x`: fault").status(), 4);
    }
}
