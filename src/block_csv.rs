//! The engine of `dart block KIND --input IN.csv --output OUT.csv`: one block over
//! logged data (the command line is in `src/cli/block_csv.rs`).
//!
//! Input columns are `port.field` leaf names (`imu.gyro.x`); every row is one release
//! of the block at its rate, with every wired input fresh. Output columns likewise,
//! one row per release; an output not written at a release repeats its last value
//! (empty cells before the first write).

use dart_framework::block::{BlockSpec, BuildContext};
use dart_framework::msg::AnySlot;
use dart_framework::{Io, Params};
use rand::SeedableRng;
use std::io::{Read, Write};

struct InputPort {
    slot: Box<dyn AnySlot>,
    /// (column index, leaf name)
    columns: Vec<(usize, String)>,
}

/// Runs a block of kind `spec` with `params` at `rate_hz` over the CSV rows of
/// `input` (named `input_name` in errors) and writes its outputs as CSV to the
/// writer `open_output` gives (called once the input header is accepted). Returns
/// the number of rows processed.
pub fn run_block_csv<R: Read, W: Write>(
    spec: &BlockSpec,
    params: &Params,
    rate_hz: u32,
    seed: u64,
    input: R,
    input_name: &str,
    open_output: impl FnOnce() -> Result<W, String>,
) -> Result<u64, String> {
    let ctx = BuildContext {
        name: spec.kind.to_string(),
        rate_hz,
        base_hz: u64::from(rate_hz),
    };
    let mut blk = (spec.build)(params, &ctx).map_err(|e| e.to_string())?;

    let mut rdr = csv::Reader::from_reader(input);
    let header: Vec<String> = rdr
        .headers()
        .map_err(|e| format!("{input_name}: {e}"))?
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
                    "{input_name}: column `{prefix}{c}` is not a field of {} (fields: {})",
                    p.msg.name,
                    wanted.join(", ")
                ));
            }
        }
        if columns.is_empty() && p.required {
            return Err(format!(
                "{input_name}: required input `{}` ({}) needs columns {}",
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
    let mut wtr = csv::Writer::from_writer(open_output()?);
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
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut stop = None;
    let mut rows = 0;
    for (k, rec) in rdr.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| format!("{input_name}:{line}: {e}"))?;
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
                    "{input_name}:{line}: column `{col}`: `{cell}` is not a number"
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
        let mut io = Io::new(spec, &refs, &mut outputs, prev).with_health(&mut health);
        let mut cx = dart_framework::block::Context::for_tool(
            k as u64, k as u64, rate_hz, &mut rng, &mut stop,
        );
        blk.step(&mut io, &mut cx);
        if let Some(f) = io.fault() {
            return Err(format!("{input_name}:{line}: block `{}`: {f}", spec.kind));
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
        rows += 1;
    }
    wtr.flush().map_err(|e| e.to_string())?;
    Ok(rows)
}
