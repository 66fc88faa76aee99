//! Sub-commands of `dart`.

mod block_csv;
mod blocks;
mod devices;
mod drivers;
mod graph;
mod hil_rt;
mod hil_run;
mod launch;
mod log;
mod node;
mod replay;
mod run;
mod sim_server;
mod vision;

use clap::{Parser, Subcommand};
use dart::{Error, Exit};

/// DART: a deterministic dataflow navigation stack for small autonomous quadrotors.
///
/// Every algorithm is a pure block with a declared rate, wired by a RON graph file.
/// Graphs run in lockstep (virtual clock, bit-exact, as fast as the CPU allows); a run
/// can be recorded to MCAP and replayed as a regression test.
///
/// Start with `dart blocks` (what exists), `dart graph check FILE` (is my graph
/// right?), `dart run FILE --lockstep --duration 10 --record run.mcap` and
/// `dart replay run.mcap`.
///
/// Exit status: 0 success; 1 a negative verdict (graph check errors or a missed
/// deadline, a replay divergence, a simulated mission not completed, a device not ok);
/// 2 a usage or input error, or a device a driver cannot open (nothing ran); 3 `run
/// --strict` and the run was not reproducible; 4 the run started and failed (a fault,
/// an output that could not be written, a `launch`ed process that died); 5 a
/// `launch`ed process hung.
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
    /// Look into recorded logs: info, CSV export, plots, merging per-process logs.
    #[command(subcommand)]
    Log(log::LogCmd),
    /// Check graph files or draw them.
    #[command(subcommand)]
    Graph(graph::GraphCmd),
    /// List the block kinds compiled into this binary, with ports, parameters, rates.
    Blocks(blocks::BlocksArgs),
    /// Run one block over a CSV file, one row per release (columns `port.field`).
    Block(block_csv::BlockArgs),
    /// List the driver kinds compiled into this binary (devices a graph's `drivers:`
    /// section can bind), with ports, health counters and parameters.
    Drivers(drivers::DriversArgs),
    /// Probe every device of a graph for bring-up (present, permissions, identity or
    /// first frame): a table, exit 0 when all are ok.
    Devices(devices::DevicesArgs),
    /// Fly a simulated mission (default: the DART-2 three-gate mission at 0.8 m/s) and
    /// print the thesis-style table of tracking errors.
    Sim(crate::sim::SimArgs),
    /// Serve a simulated mission over UDP to a drone graph run with `dart run GRAPH
    /// --lockstep --sim ADDR` (hardware in the loop, docs/hil.md); prints the mission
    /// table and the link's counters at the end of each session.
    SimServer(sim_server::SimServerArgs),
    /// Detect fiducial tags in image files (corners, and poses with --camera).
    Detect(vision::DetectArgs),
    /// Calibrate a camera from chessboard images; writes a camera file (RON).
    Calibrate(vision::CalibrateArgs),
    /// Fit marker_camera's noise model to rendered frames through the detector.
    VisionFit(vision::VisionFitArgs),
}

/// Runs the command; the exit statuses are the table of [`dart::error`].
pub fn dispatch(cli: Cli) -> Result<Exit, Error> {
    match cli.cmd {
        Cmd::Run(a) => run::run(a),
        Cmd::Launch(a) => launch::launch(a),
        Cmd::Node(a) => node::node(a),
        Cmd::Replay(a) => replay::replay(a),
        Cmd::Log(c) => log::log(c),
        Cmd::Graph(g) => graph::graph(g),
        Cmd::Blocks(a) => blocks::blocks(a),
        Cmd::Block(a) => block_csv::block(a),
        Cmd::Drivers(a) => drivers::drivers(a),
        Cmd::Devices(a) => devices::devices(a),
        Cmd::Sim(a) => crate::sim::sim(a),
        Cmd::SimServer(a) => sim_server::sim_server(a),
        Cmd::Detect(a) => vision::detect(a),
        Cmd::Calibrate(a) => vision::calibrate(a),
        Cmd::VisionFit(a) => vision::vision_fit(a),
    }
}
