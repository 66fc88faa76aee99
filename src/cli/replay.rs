//! `dart replay`.

use clap::Args;
use dart::load::{platform, read_log, registry};
use dart::{Error, Exit};
use dart_framework::graph::Override;
use dart_framework::record::{Log, ReplayReport, replay_on};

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
/// (printed as `tick T block B port P` with expected and actual values). On a platform
/// that differs from the log's, the non-portable blocks are fed from the log, and the
/// replay says which (docs/determinism.md).
pub fn replay(a: ReplayArgs) -> Result<Exit, Error> {
    let log = read_log(&a.log)?;
    let reg = registry()?;
    let here = platform();
    let report = replay_on(&log, &reg, &a.params, &a.sources, &here).map_err(|e| match e {
        dart_framework::record::LogError::Graph(lines) => Error::GraphText(lines),
        e => Error::input(e),
    })?;
    if let dart_framework::exec::RunEnd::Fault(f) = &report.end {
        return Err(Error::run(f));
    }
    print_platform(&log, &report);
    match report.divergence {
        // nothing re-executed was recorded (every block fed from the log, or no
        // publication before the end): nothing was checked, which is not "ok"
        None if report.compared == 0 => Err(Error::Input(format!(
            "{}: nothing to compare: no block that the replay re-executes has a recorded \
             publication up to tick {} ({} source samples fed; the sources are the blocks \
             without inputs{}), so nothing was checked",
            a.log,
            log.end_tick,
            report.fed,
            if a.sources.is_empty() {
                String::new()
            } else {
                format!(" and --sources {}", a.sources.join(","))
            }
        ))),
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

/// What a replay on another platform did about the blocks that are not portable.
fn print_platform(log: &Log, r: &ReplayReport) {
    if r.platform_differences.is_empty() {
        return;
    }
    println!(
        "recorded on another platform: {}",
        r.platform_differences.join("; ")
    );
    if let Some(p) = &log.platform {
        println!("  recorded on {p}");
    }
    let show = |fed: bool| -> Vec<String> {
        r.not_portable
            .iter()
            .filter(|n| n.fed == fed)
            .map(|n| format!("{} ({})", n.block, n.kind))
            .collect()
    };
    let (fed, ran) = (show(true), show(false));
    if !fed.is_empty() {
        println!(
            "not portable, so fed from the log instead of re-executed: {}",
            fed.join(", ")
        );
    }
    if !ran.is_empty() {
        println!(
            "not portable but not all their outputs were recorded, so re-executed and compared \
             (a divergence in or after them may be the platform's): {}",
            ran.join(", ")
        );
    }
    if r.not_portable.is_empty() {
        println!("every block of the graph is portable: all compared");
    }
}
