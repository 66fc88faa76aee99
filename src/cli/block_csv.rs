//! `dart block KIND --input IN.csv --output OUT.csv`: one block over logged data.
//!
//! Input columns are `port.field` leaf names (`imu.gyro.x`); every row is one release
//! of the block at its rate, with every wired input fresh. Output columns likewise,
//! one row per release; an output not written at a release repeats its last value
//! (empty cells before the first write).

use super::registry;
use clap::Args;
use dart_framework::block::BuildContext;
use dart_framework::msg::AnySlot;
use dart_framework::{Io, Params};
use rand::SeedableRng;
use std::process::ExitCode;

#[derive(Args)]
pub struct BlockArgs {
    /// Block kind (see `dart blocks`).
    pub kind: String,
    /// Parameter NAME=VALUE (VALUE in RON syntax), repeatable.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Input CSV: a header of `port.field` columns, one row per release.
    #[arg(long)]
    pub input: String,
    /// Output CSV to write.
    #[arg(long)]
    pub output: String,
    /// Rate in Hz (default: the kind's default rate).
    #[arg(long)]
    pub rate: Option<u32>,
    /// Seed of the block's random generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

struct InputPort {
    slot: Box<dyn AnySlot>,
    /// (column index, leaf name)
    columns: Vec<(usize, String)>,
}

pub fn block(a: BlockArgs) -> Result<ExitCode, String> {
    let reg = registry().map_err(|e| e.to_string())?;
    let spec = *reg
        .get(&a.kind)
        .ok_or_else(|| format!("unknown block kind `{}`", a.kind))?;
    let given: Vec<(String, String)> = a
        .params
        .iter()
        .map(|p| {
            p.split_once('=')
                .map(|(n, v)| (n.trim().to_string(), v.trim().to_string()))
                .ok_or_else(|| format!("--param `{p}`: expected NAME=VALUE"))
        })
        .collect::<Result<_, _>>()?;
    let pairs: Vec<(&str, &str)> = given
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_str()))
        .collect();
    let params = Params::resolve(spec.params, &pairs).map_err(|e| e.to_string())?;
    let rate_hz = a.rate.unwrap_or(spec.default_rate);
    if !spec.rates.allows(rate_hz) {
        return Err(format!(
            "rate {rate_hz} Hz not allowed for `{}` ({})",
            spec.kind, spec.rates
        ));
    }
    let ctx = BuildContext {
        name: spec.kind.to_string(),
        rate_hz,
        base_hz: u64::from(rate_hz),
    };
    let mut blk = (spec.build)(&params, &ctx).map_err(|e| e.to_string())?;

    let mut rdr = csv::Reader::from_path(&a.input).map_err(|e| format!("{}: {e}", a.input))?;
    let header: Vec<String> = rdr
        .headers()
        .map_err(|e| format!("{}: {e}", a.input))?
        .iter()
        .map(|h| h.trim().to_string())
        .collect();
    let mut inputs = Vec::new();
    for p in spec.inputs {
        let prefix = format!("{}.", p.name);
        let columns: Vec<(usize, String)> = header
            .iter()
            .enumerate()
            .filter_map(|(i, h)| h.strip_prefix(&prefix).map(|leaf| (i, leaf.to_string())))
            .collect();
        let wanted = p.msg.columns();
        for (_, c) in &columns {
            if !wanted.contains(c) {
                return Err(format!(
                    "{}: column `{prefix}{c}` is not a field of {} (fields: {})",
                    a.input,
                    p.msg.name,
                    wanted.join(", ")
                ));
            }
        }
        if columns.is_empty() && p.required {
            return Err(format!(
                "{}: required input `{}` ({}) needs columns {}",
                a.input,
                p.name,
                p.msg.name,
                wanted
                    .iter()
                    .map(|w| format!("{prefix}{w}"))
                    .collect::<Vec<_>>()
                    .join(",")
            ));
        }
        inputs.push((!columns.is_empty()).then(|| InputPort {
            slot: p.msg.new_slot(),
            columns,
        }));
    }
    let mut outputs: Vec<Box<dyn AnySlot>> =
        spec.outputs.iter().map(|p| p.msg.new_slot()).collect();
    let mut ever = vec![false; outputs.len()];
    let mut health = dart_framework::msg::Health::default();
    let mut wtr = csv::Writer::from_path(&a.output).map_err(|e| format!("{}: {e}", a.output))?;
    let out_header: Vec<String> = spec
        .outputs
        .iter()
        .flat_map(|p| {
            p.msg
                .columns()
                .into_iter()
                .map(move |c| format!("{}.{c}", p.name))
        })
        .collect();
    wtr.write_record(&out_header).map_err(|e| e.to_string())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let mut stop = None;
    for (k, rec) in rdr.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| format!("{}:{line}: {e}", a.input))?;
        for port in inputs.iter_mut().flatten() {
            let mut bad = None;
            let missing = port.slot.set_leaves(&mut |leaf| {
                let (i, _) = port.columns.iter().find(|(_, c)| c == leaf)?;
                let cell = rec.get(*i).unwrap_or("").trim();
                match cell.parse::<f64>() {
                    Ok(v) => Some(v),
                    Err(_) => {
                        bad.get_or_insert((header[*i].clone(), cell.to_string()));
                        Some(f64::NAN)
                    }
                }
            });
            if let Some((col, cell)) = bad {
                return Err(format!(
                    "{}:{line}: column `{col}`: `{cell}` is not a number",
                    a.input
                ));
            }
            drop(missing); // absent fields keep their default value
            port.slot.set_tick(Some(k as u64));
        }
        let refs: Vec<Option<&dyn AnySlot>> = inputs
            .iter()
            .map(|p| p.as_ref().map(|p| &*p.slot))
            .collect();
        let prev = k.checked_sub(1).map(|p| p as u64);
        let mut io = Io::new(&spec, &refs, &mut outputs, prev).with_health(&mut health);
        let mut cx = dart_framework::block::Context::for_tool(
            k as u64, k as u64, rate_hz, &mut rng, &mut stop,
        );
        blk.step(&mut io, &mut cx);
        if let Some(f) = io.fault() {
            return Err(format!("{}:{line}: block `{}`: {f}", a.input, spec.kind));
        }
        let mask = io.written_mask();
        let mut row = Vec::with_capacity(out_header.len());
        for (i, s) in outputs.iter().enumerate() {
            ever[i] |= mask & (1 << i) != 0;
            for (_, v) in s.leaves() {
                row.push(if ever[i] {
                    format!("{}", v.as_f64())
                } else {
                    String::new()
                });
            }
        }
        wtr.write_record(&row).map_err(|e| e.to_string())?;
    }
    wtr.flush().map_err(|e| e.to_string())?;
    Ok(ExitCode::SUCCESS)
}
