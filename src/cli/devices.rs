//! `dart devices GRAPH`: probes every device of a graph for bring-up.

use clap::Args;
use dart::load::load_graph;
use dart::{Error, Exit};
use dart_framework::driver::{DriverContext, Probe, ProbeStatus};
use dart_framework::graph::Override;
use std::time::Duration;

#[derive(Args)]
pub struct DevicesArgs {
    /// Graph file (RON), or the name of a built-in graph.
    pub graph: String,
    /// Longest wait for a device's first frame or message, seconds.
    #[arg(long, default_value_t = 2.0, value_name = "SECONDS")]
    pub wait: f64,
    /// Only the drivers of this process.
    #[arg(long, value_name = "NAME")]
    pub process: Option<String>,
    /// Override a parameter first: NODE.NAME=VALUE (VALUE in RON syntax), repeatable.
    #[arg(long = "param", value_name = "NODE.NAME=VALUE")]
    pub params: Vec<Override>,
}

/// Probes each driver node's devices (present, permissions, exclusive open, identity
/// register or first frame / message) and prints one row per device. Exit 0 when every
/// device is ok, 1 otherwise (a device missing, denied, busy, silent or wrong).
pub fn devices(a: DevicesArgs) -> Result<Exit, Error> {
    if !(a.wait.is_finite() && (0.05..=60.0).contains(&a.wait)) {
        return Err(Error::Input(format!(
            "--wait {}: must be in [0.05, 60] seconds",
            dart::error::num(a.wait)
        )));
    }
    let g = load_graph(&a.graph, &a.params)?;
    let nodes: Vec<usize> = g
        .drivers()
        .into_iter()
        .filter(|&i| a.process.as_deref().is_none_or(|p| g.process(i) == p))
        .collect();
    if nodes.is_empty() {
        println!("{}: no drivers (nothing to probe)", a.graph);
        return Ok(Exit::Ok);
    }
    let wait = Duration::from_secs_f64(a.wait);
    // (driver, kind, graph line, probe)
    type Row = (String, String, String, Probe);
    let mut rows: Vec<Row> = Vec::new();
    for i in nodes {
        let b = &g.blocks[i];
        let Some(spec) = b.driver else { continue };
        let ctx = DriverContext {
            name: b.name.clone(),
            rate_hz: b.rate_hz,
            base_hz: g.time.base_hz,
        };
        eprintln!("probing `{}` ({}) ...", b.name, b.kind);
        for p in (spec.probe)(&b.params, &ctx, wait) {
            rows.push((b.name.clone(), b.kind.clone(), b.loc.to_string(), p));
        }
    }
    let w = |f: &dyn Fn(&Row) -> usize, min: usize| rows.iter().map(f).max().unwrap_or(0).max(min);
    let (wn, wk, wd) = (
        w(&|r| r.0.len(), 6),
        w(&|r| r.1.len(), 4),
        w(&|r| r.3.device.len().min(48), 6),
    );
    println!(
        "{:<wn$}  {:<wk$}  {:<wd$}  {:<7}  detail",
        "driver", "kind", "device", "status"
    );
    let mut ok = true;
    for (name, kind, loc, p) in &rows {
        ok &= p.status == ProbeStatus::Ok;
        let device: String = p.device.chars().take(48).collect();
        println!(
            "{name:<wn$}  {kind:<wk$}  {device:<wd$}  {:<7}  {}{}",
            p.status.label(),
            p.detail,
            if p.status == ProbeStatus::Ok {
                String::new()
            } else {
                format!(" [{loc}]")
            }
        );
    }
    let bad = rows
        .iter()
        .filter(|r| r.3.status != ProbeStatus::Ok)
        .count();
    if ok {
        println!("all {} devices ok", rows.len());
        Ok(Exit::Ok)
    } else {
        println!("{bad} of {} devices not ok", rows.len());
        Ok(Exit::Negative)
    }
}
