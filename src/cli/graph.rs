//! `dart graph check|dot`.

use super::{builtin_graphs, load_graph, registry};
use clap::Subcommand;
use dart_framework::graph::{self, FsSource};
use std::process::ExitCode;

#[derive(Subcommand)]
pub enum GraphCmd {
    /// Check graph files: exit 0 when all are valid, else print
    /// `FILE:LINE:COL: error: ...` for every problem and exit 1.
    Check {
        /// Graph files (RON).
        #[arg(required = true)]
        files: Vec<String>,
    },
    /// Print the Graphviz (dot) drawing of a graph: blocks, rates and wires.
    Dot {
        /// Graph file (RON).
        file: String,
    },
}

pub fn graph(cmd: GraphCmd) -> Result<ExitCode, String> {
    match cmd {
        GraphCmd::Check { files } => {
            let reg = registry();
            let builtin = builtin_graphs();
            let src = FsSource {
                builtin: Some(&builtin),
            };
            let mut ok = true;
            for f in &files {
                match graph::load_checked(&src, f, &reg, &[]) {
                    Ok(g) => println!(
                        "{f}: ok ({} blocks, {} wires, base tick {} Hz)",
                        g.blocks.len(),
                        g.wires.len(),
                        g.time.base_hz
                    ),
                    Err(es) => {
                        ok = false;
                        for e in es {
                            println!("{e}");
                        }
                    }
                }
            }
            Ok(if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        GraphCmd::Dot { file } => {
            let g = load_graph(&file, &[])?;
            print!("{}", graph::to_dot(&g));
            Ok(ExitCode::SUCCESS)
        }
    }
}
