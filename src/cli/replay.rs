//! `dart replay`.

use super::registry;
use clap::Args;
use dart_framework::graph::Override;
use dart_framework::record::{Log, replay as replay_log};
use std::process::ExitCode;

#[derive(Args)]
pub struct ReplayArgs {
    /// A log written by `dart run --record` (or `dart sim --record`).
    pub log: String,
    /// Override a parameter before re-executing: BLOCK.NAME=VALUE (RON), repeatable.
    #[arg(long = "param", value_name = "BLOCK.NAME=VALUE")]
    pub params: Vec<Override>,
    /// Comma-separated blocks whose recorded outputs are fed back instead of running
    /// them (default: the blocks with no inputs).
    #[arg(long, value_delimiter = ',')]
    pub sources: Vec<String>,
}

/// Exit 0 when every recorded output is reproduced bit for bit, 1 on a divergence
/// (printed as `tick T block B port P` with expected and actual values).
pub fn replay(a: ReplayArgs) -> Result<ExitCode, String> {
    let log = Log::read_file(&a.log).map_err(|e| e.to_string())?;
    let reg = registry().map_err(|e| e.to_string())?;
    let report = replay_log(&log, &reg, &a.params, &a.sources).map_err(|e| e.to_string())?;
    if let dart_framework::exec::RunEnd::Fault(f) = &report.end {
        return Err(f.to_string());
    }
    match report.divergence {
        None => {
            println!(
                "replay ok: {} publications compared bit for bit, {} source samples fed, up to tick {}",
                report.compared, report.fed, log.end_tick
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(d) => {
            print!("divergence at {d}");
            Ok(ExitCode::from(1))
        }
    }
}
