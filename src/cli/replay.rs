//! `dart replay`.

use clap::Args;
use dart::load::{read_log, registry};
use dart::{Error, Exit};
use dart_framework::graph::Override;
use dart_framework::record::replay as replay_log;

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
pub fn replay(a: ReplayArgs) -> Result<Exit, Error> {
    let log = read_log(&a.log)?;
    let reg = registry()?;
    let report = replay_log(&log, &reg, &a.params, &a.sources).map_err(|e| match e {
        dart_framework::record::LogError::Graph(lines) => Error::GraphText(lines),
        e => Error::input(e),
    })?;
    if let dart_framework::exec::RunEnd::Fault(f) = &report.end {
        return Err(Error::run(f));
    }
    match report.divergence {
        None => {
            println!(
                "replay ok: {} publications compared bit for bit, {} source samples fed, up to tick {}",
                report.compared, report.fed, log.end_tick
            );
            Ok(Exit::Ok)
        }
        Some(d) => {
            print!("divergence at {d}");
            Ok(Exit::Negative)
        }
    }
}
