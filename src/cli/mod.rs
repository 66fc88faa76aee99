//! Sub-commands of `dart`.

mod block_csv;
mod blocks;
pub mod display;
mod graph;
mod launch;
mod node;
mod replay;
mod run;
mod vision;

pub use run::on_interrupt;

use clap::{Parser, Subcommand};
use dart_framework::graph::{FsSource, GraphError, Override};
use std::process::ExitCode;

/// DART: a deterministic dataflow navigation stack for small autonomous quadrotors.
///
/// Every algorithm is a pure block with a declared rate, wired by a RON graph file.
/// Graphs run in lockstep (virtual clock, bit-exact, as fast as the CPU allows); a run
/// can be recorded to MCAP and replayed as a regression test.
///
/// Start with `dart blocks` (what exists), `dart graph check FILE` (is my graph
/// right?), `dart run FILE --lockstep --duration 10 --record run.mcap` and
/// `dart replay run.mcap`.
#[derive(Parser)]
#[command(name = "dart", version, about, long_about, max_term_width = 100)]
pub struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a graph: in real time (rate-monotonic threads on the wall clock, the same
    /// results as lockstep when deadlines are met), or with --lockstep on a virtual clock.
    Run(run::RunArgs),
    /// Run a graph as one OS process per placement (`process:`), linked by iceoryx2
    /// shared memory, in lockstep (bit-identical to `dart run --lockstep`) or in real
    /// time; supervises them and stops the run when one dies or hangs.
    Launch(launch::LaunchArgs),
    /// One process of a multi-process run (started by `dart launch`).
    Node(node::NodeArgs),
    /// Re-execute a recorded log and compare every recorded wire bit for bit.
    Replay(replay::ReplayArgs),
    /// Check graph files or draw them.
    #[command(subcommand)]
    Graph(graph::GraphCmd),
    /// List the block kinds compiled into this binary, with ports, parameters, rates.
    Blocks(blocks::BlocksArgs),
    /// Run one block over a CSV file, one row per release (columns `port.field`).
    Block(block_csv::BlockArgs),
    /// Fly a simulated mission (default: the DART-2 three-gate mission at 0.8 m/s) and
    /// print the thesis-style table of tracking errors.
    Sim(crate::sim::SimArgs),
    /// Detect fiducial tags in image files (corners, and poses with --camera).
    Detect(vision::DetectArgs),
    /// Calibrate a camera from chessboard images; writes a camera file (RON).
    Calibrate(vision::CalibrateArgs),
    /// Fit marker_camera's noise model to rendered frames through the detector.
    VisionFit(vision::VisionFitArgs),
}

pub fn dispatch(cli: Cli) -> Result<ExitCode, String> {
    match cli.cmd {
        Cmd::Run(a) => run::run(a),
        Cmd::Launch(a) => launch::launch(a),
        Cmd::Node(a) => node::node(a),
        Cmd::Replay(a) => replay::replay(a),
        Cmd::Graph(g) => graph::graph(g),
        Cmd::Blocks(a) => blocks::blocks(a),
        Cmd::Block(a) => block_csv::block(a),
        Cmd::Sim(a) => crate::sim::sim(a),
        Cmd::Detect(a) => vision::detect(a),
        Cmd::Calibrate(a) => vision::calibrate(a),
        Cmd::VisionFit(a) => vision::vision_fit(a),
    }
}

pub use dart::{builtin_graphs, registry};

/// Loads and checks a graph file (falling back to a built-in graph of that name).
pub fn load_graph(path: &str, overrides: &[Override]) -> Result<dart_framework::Graph, String> {
    let builtin = builtin_graphs();
    let src = FsSource {
        builtin: Some(&builtin),
    };
    dart_framework::graph::load_checked(
        &src,
        path,
        &registry().map_err(|e| e.to_string())?,
        overrides,
    )
    .map_err(join_errors)
}

/// [`load_graph`] for a graph that is to run: a partial base (`partial: true`) is
/// refused too.
pub fn load_runnable(path: &str, overrides: &[Override]) -> Result<dart_framework::Graph, String> {
    let builtin = builtin_graphs();
    let src = FsSource {
        builtin: Some(&builtin),
    };
    dart_framework::graph::load_runnable(
        &src,
        path,
        &registry().map_err(|e| e.to_string())?,
        overrides,
    )
    .map_err(join_errors)
}

/// Ticks of a duration given on the command line as `--FLAG SECONDS`.
pub fn duration_ticks(
    time: &dart_framework::TimeBase,
    flag: &str,
    seconds: f64,
) -> Result<dart_framework::Tick, String> {
    let shown = dart_framework::time::fmt_seconds(seconds);
    match time.ticks(seconds) {
        Ok(t) if t > 0 => Ok(t),
        Ok(_) => Err(format!(
            "--{flag} {shown}: shorter than one base tick (1/{} s)",
            time.base_hz
        )),
        Err(e) => Err(format!("--{flag}: {e}")),
    }
}

pub fn join_errors(es: Vec<GraphError>) -> String {
    es.iter()
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join("\n")
}
