//! `dart blocks`: the registry.

use clap::Args;
use dart::load::registry;
use dart::{Error, Exit};
use dart_framework::BlockSpec;
use serde_json::{Value, json};

#[derive(Args)]
pub struct BlocksArgs {
    /// Only this kind.
    pub kind: Option<String>,
    /// Machine-readable JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// The Markdown tables of docs/*.md (ports, health counters, parameters).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
}

fn rates_json(s: &BlockSpec) -> Value {
    match s.rates {
        dart_framework::RateSpec::List(l) => json!({ "list": l }),
        dart_framework::RateSpec::Range { min, max } => json!({ "min": min, "max": max }),
    }
}

fn spec_json(s: &BlockSpec) -> Value {
    let port = |p: &dart_framework::PortSpec| {
        json!({ "name": p.name, "type": p.msg.name, "required": p.required, "doc": p.doc,
                "columns": p.msg.columns() })
    };
    json!({
        "kind": s.kind,
        "doc": s.doc,
        "default_rate": s.default_rate,
        "rates": rates_json(s),
        "portable": s.portable,
        "inputs": s.inputs.iter().map(port).collect::<Vec<_>>(),
        "outputs": s.outputs.iter().map(|p| {
            json!({ "name": p.name, "type": p.msg.name, "doc": p.doc, "columns": p.msg.columns(),
                    "counters": p.counters.iter().map(|c| json!({
                        "index": c.index, "name": c.name, "doc": c.doc,
                    })).collect::<Vec<_>>() })
        }).collect::<Vec<_>>(),
        "params": s.params.iter().map(|p| json!({
            "name": p.name, "type": p.kind.to_string(), "unit": p.unit,
            "default": p.default, "required": p.default.is_none(), "doc": p.doc,
        })).collect::<Vec<_>>(),
    })
}

fn spec_text(s: &BlockSpec) -> String {
    let mut t = format!(
        "{}  ({}, default {} Hz)\n  {}\n",
        s.kind, s.rates, s.default_rate, s.doc
    );
    if !s.portable {
        t.push_str(
            "  not portable: its bits depend on the architecture and CPU; replay on another \
             platform feeds its recorded outputs (docs/determinism.md)\n",
        );
    }
    for p in s.inputs {
        let req = if p.required { "required" } else { "optional" };
        t.push_str(&format!(
            "  in  {:<12} {:<18} {req}  {}\n",
            p.name, p.msg.name, p.doc
        ));
    }
    for p in s.outputs {
        t.push_str(&format!(
            "  out {:<12} {:<18} {}\n",
            p.name, p.msg.name, p.doc
        ));
        for c in p.counters {
            t.push_str(&format!(
                "        counts.{} {:<18} {}\n",
                c.index, c.name, c.doc
            ));
        }
    }
    for p in s.params {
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

pub fn blocks(a: BlocksArgs) -> Result<Exit, Error> {
    let reg = registry()?;
    let specs: Vec<&BlockSpec> = match &a.kind {
        Some(k) => vec![reg.get(k).ok_or_else(|| {
            let hint = reg
                .suggest(k)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            format!("unknown block kind `{k}`{hint}")
        })?],
        None => reg.iter().collect(),
    };
    print_specs(
        &specs,
        a.markdown,
        a.json,
        |s| dart::docs::markdown(s),
        |s| spec_json(s),
        |s| spec_text(s),
    )
}

/// Prints the specs of `dart blocks` / `dart drivers`: as Markdown (the docs' generated
/// sections), one JSON array, or the text listing.
pub(super) fn print_specs<S>(
    specs: &[S],
    markdown: bool,
    json: bool,
    as_markdown: impl Fn(&S) -> String,
    as_json: impl Fn(&S) -> Value,
    as_text: impl Fn(&S) -> String,
) -> Result<Exit, Error> {
    if markdown {
        for s in specs {
            println!("{}", as_markdown(s));
        }
    } else if json {
        let v: Vec<Value> = specs.iter().map(as_json).collect();
        println!("{}", serde_json::to_string_pretty(&v).map_err(Error::run)?);
    } else {
        for s in specs {
            println!("{}", as_text(s));
        }
    }
    Ok(Exit::Ok)
}
