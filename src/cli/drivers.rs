//! `dart drivers`: the driver kinds compiled into this binary (like `dart blocks`).

use clap::Args;
use dart::load::registry;
use dart::{Error, Exit};
use dart_framework::DriverSpec;
use serde_json::{Value, json};

#[derive(Args)]
pub struct DriversArgs {
    /// Only this kind.
    pub kind: Option<String>,
    /// Machine-readable JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// The Markdown tables of docs/drivers.md (ports, health counters, parameters).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
}

fn rates_json(d: &DriverSpec) -> Value {
    match d.rates {
        dart_framework::RateSpec::List(l) => json!({ "list": l }),
        dart_framework::RateSpec::Range { min, max } => json!({ "min": min, "max": max }),
    }
}

fn spec_json(d: &DriverSpec) -> Value {
    let port = |p: &dart_framework::PortSpec| {
        json!({ "name": p.name, "type": p.msg.name, "required": p.required, "doc": p.doc,
                "counters": p.counters.iter().map(|c| json!({
                    "index": c.index, "name": c.name, "doc": c.doc,
                })).collect::<Vec<_>>() })
    };
    json!({
        "kind": d.kind,
        "doc": d.doc,
        "default_rate": d.default_rate,
        "rates": rates_json(d),
        "streams": d.streams,
        "inputs": d.inputs.iter().map(port).collect::<Vec<_>>(),
        "outputs": d.outputs.iter().map(port).collect::<Vec<_>>(),
        "params": d.params.iter().map(|p| json!({
            "name": p.name, "type": p.kind.to_string(), "unit": p.unit,
            "default": p.default, "required": p.default.is_none(), "doc": p.doc,
        })).collect::<Vec<_>>(),
    })
}

fn spec_text(d: &DriverSpec) -> String {
    let mut t = format!(
        "{}  (driver, {}, default {} Hz)\n  {}\n",
        d.kind, d.rates, d.default_rate, d.doc
    );
    for p in d.outputs {
        let stream = if d.streams.contains(&p.name) {
            "  [stream: readers at >= the driver's rate]"
        } else {
            ""
        };
        t.push_str(&format!(
            "  out {:<12} {:<18} {}{stream}\n",
            p.name, p.msg.name, p.doc
        ));
        for c in p.counters {
            t.push_str(&format!(
                "        counts.{} {:<18} {}\n",
                c.index, c.name, c.doc
            ));
        }
    }
    for p in d.inputs {
        let req = if p.required { "required" } else { "optional" };
        t.push_str(&format!(
            "  in  {:<12} {:<18} {req}  {}\n",
            p.name, p.msg.name, p.doc
        ));
    }
    for p in d.params {
        let def = p
            .default
            .map_or("required".to_string(), |d| format!("= {d}"));
        t.push_str(&format!(
            "  param {} [{}] {}  {def}  {}\n",
            p.name, p.unit, p.kind, p.doc
        ));
    }
    t
}

pub fn drivers(a: DriversArgs) -> Result<Exit, Error> {
    let reg = registry()?;
    let specs: Vec<&DriverSpec> = match &a.kind {
        Some(k) => vec![reg.driver(k).ok_or_else(|| {
            if reg.get(k).is_some() {
                return format!("`{k}` is a block kind: `dart blocks {k}` describes it");
            }
            let hint = reg
                .suggest_driver(k)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            format!("unknown driver kind `{k}`{hint}; `dart drivers` lists them")
        })?],
        None => reg.drivers().collect(),
    };
    super::blocks::print_specs(
        &specs,
        a.markdown,
        a.json,
        |d| dart::docs::driver_markdown(d),
        |d| spec_json(d),
        |d| spec_text(d),
    )
}

/// A graph with driver nodes does not run in lockstep: there, their outputs come from a
/// log. The error says how to get one and how to use it.
pub fn refuse_lockstep(name: &str, g: &dart_framework::Graph) -> Result<(), Error> {
    let nodes: Vec<String> = g
        .drivers()
        .iter()
        .map(|&i| format!("`{}` at {}", g.blocks[i].name, g.blocks[i].loc))
        .collect();
    if nodes.is_empty() {
        return Ok(());
    }
    Err(Error::Input(format!(
        "`{name}` has driver nodes ({}): in lockstep their outputs come from a log, not from \
         devices. Fly it in real time and record it (`dart run {name} --record flight.mcap`), \
         then re-execute every block on the desk with `dart replay flight.mcap`; without the \
         hardware, `dart devices {name}` says which devices are missing",
        nodes.join(", ")
    )))
}
