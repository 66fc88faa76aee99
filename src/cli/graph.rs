//! `dart graph check|expand|dot`.

use clap::Subcommand;
use dart::load::{builtin_graphs, duration_ticks, load_graph, registry};
use dart::{Error, Exit};
use dart_framework::graph::{self, FsSource, Override};

#[derive(Subcommand)]
pub enum GraphCmd {
    /// Check graph files: exit 0 when all are valid, else print
    /// `FILE:LINE:COL: error: ...` for every problem and exit 1.
    Check {
        /// Graph files (RON).
        #[arg(required = true)]
        files: Vec<String>,
        /// Also run response-time analysis of the rate-monotonic task set (one thread
        /// per rate, higher rate = higher priority) and say whether every deadline is
        /// met, with the margin per block. Worst-case step times come from each block's
        /// `wcet:` in the graph, else from a lockstep calibration run (max x --margin).
        #[arg(long)]
        rta: bool,
        /// Logical seconds of the lockstep calibration run.
        #[arg(long, default_value_t = 3.0, value_name = "SECONDS")]
        calibrate: f64,
        /// Safety factor on the measured worst-case step times.
        #[arg(long, default_value_t = 2.0)]
        margin: f64,
        /// Seed of the calibration run.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Print the merged graph (includes, removals and overrides applied, each block's
    /// process written out) as one self-contained RON file, which checks and runs
    /// exactly as FILE does. Exit 1 with the errors when FILE does not check.
    Expand {
        /// Graph file (RON), or the name of a built-in graph.
        file: String,
        /// Override a parameter first: BLOCK.NAME=VALUE (VALUE in RON syntax), repeatable.
        #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
        params: Vec<Override>,
    },
    /// Print the Graphviz (dot) drawing of a graph: blocks, rates and wires; one cluster
    /// per process, wires between processes dashed and red.
    Dot {
        /// Graph file (RON).
        file: String,
    },
}

pub fn graph(cmd: GraphCmd) -> Result<Exit, Error> {
    match cmd {
        GraphCmd::Check {
            files,
            rta,
            calibrate,
            margin,
            seed,
        } => {
            if !(calibrate > 0.0 && calibrate <= 3600.0) {
                return Err(Error::Input(format!(
                    "--calibrate {}: must be in (0, 3600] seconds",
                    dart::error::num(calibrate)
                )));
            }
            if !((1.0..=1000.0).contains(&margin)) {
                return Err(Error::Input(format!(
                    "--margin {}: must be in [1, 1000]",
                    dart::error::num(margin)
                )));
            }
            let reg = registry()?;
            let builtin = builtin_graphs();
            let src = FsSource {
                builtin: Some(&builtin),
            };
            let mut ok = true;
            for f in &files {
                let merged = graph::load(&src, f);
                match merged.check(&reg) {
                    Ok(g) => {
                        let names: Vec<&str> = merged.value_names().collect();
                        if g.blocks.is_empty() {
                            // a file of named values only (graphs/files/shared.ron)
                            println!("{f}: ok (named values only: {})", names.join(", "));
                        } else {
                            println!("{f}: ok ({})", summary(&g, merged.partial));
                        }
                        if rta {
                            ok &= check_rta(g, calibrate, margin, seed)?;
                        }
                    }
                    Err(es) => {
                        ok = false;
                        for e in es {
                            println!("{e}");
                        }
                    }
                }
            }
            Ok(if ok { Exit::Ok } else { Exit::Negative })
        }
        GraphCmd::Expand { file, params } => {
            let g = load_graph(&file, &params)?;
            print!("{}", g.text);
            Ok(Exit::Ok)
        }
        GraphCmd::Dot { file } => {
            let g = load_graph(&file, &[])?;
            print!("{}", graph::to_dot(&g));
            Ok(Exit::Ok)
        }
    }
}

/// `13 blocks, 19 wires, base tick 33000 Hz`, then the processes when there are
/// several and `partial` for a base.
fn summary(g: &dart_framework::Graph, partial: bool) -> String {
    let drivers = g.drivers().len();
    let mut s = format!(
        "{} blocks, {}{} wires, base tick {} Hz",
        g.blocks.len() - drivers,
        if drivers > 0 {
            format!("{drivers} drivers, ")
        } else {
            String::new()
        },
        g.wires.len(),
        g.time.base_hz
    );
    let processes = g.processes();
    if processes.len() > 1 {
        s.push_str(&format!(
            "; processes {}, {} wires between them",
            processes.join(", "),
            g.cross_process_wires().count()
        ));
    }
    if partial {
        s.push_str("; partial: a base meant to be included");
    }
    s
}

/// Prints the response-time analysis of `g`; true when every deadline is met.
fn check_rta(
    g: dart_framework::Graph,
    calibrate: f64,
    margin: f64,
    seed: u64,
) -> Result<bool, Error> {
    use dart_framework::exec::{Runtime, rta};
    let need_calibration = g.blocks.iter().any(|b| b.wcet_s.is_none());
    let measured = if need_calibration {
        let end = duration_ticks(&g.time, "calibrate", calibrate)?;
        let mut rt = Runtime::new(g.clone(), seed).map_err(Error::input)?;
        rt.enable_profiling();
        rt.run_until(end, &mut ());
        rt.max_step_ns()
    } else {
        vec![0; g.blocks.len()]
    };
    let wcet: Vec<f64> = g
        .blocks
        .iter()
        .zip(&measured)
        .map(|(b, &m)| b.wcet_s.unwrap_or(m as f64 / 1e9 * margin))
        .collect();
    let verdicts = rta::analyse(&g, &wcet);
    println!(
        "response-time analysis (rate monotonic, one thread per rate, blocks of a rate in graph order{}):",
        if need_calibration {
            format!("; measured WCET = max of a {calibrate} s lockstep run x {margin}")
        } else {
            String::new()
        }
    );
    println!(
        "  {:<20} {:>6} {:>12} {:>12} {:>12} {:>12}  verdict",
        "block", "Hz", "wcet (us)", "R (us)", "D (us)", "margin (us)"
    );
    let mut all = true;
    for (v, b) in verdicts.iter().zip(&g.blocks) {
        all &= v.ok;
        println!(
            "  {:<20} {:>6} {:>12.1} {:>12} {:>12.1} {:>12}  {}{}",
            v.block,
            v.rate_hz,
            v.wcet_s * 1e6,
            v.response_s
                .map_or("> D".to_string(), |r| format!("{:.1}", r * 1e6)),
            v.deadline_s * 1e6,
            if v.ok {
                format!("{:.1}", v.margin_s * 1e6)
            } else {
                "-".to_string()
            },
            if v.ok {
                "meets its deadline"
            } else {
                "MISSES its deadline"
            },
            if b.wcet_s.is_some() {
                " (wcet from graph)"
            } else {
                ""
            }
        );
    }
    println!(
        "{}",
        if all {
            "schedulable: every deadline is met"
        } else {
            "NOT schedulable: some deadline is missed"
        }
    );
    Ok(all)
}
