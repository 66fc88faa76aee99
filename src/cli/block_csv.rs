//! `dart block KIND --input IN.csv --output OUT.csv`: one block over logged data (the
//! CSV engine is `dart::block_csv`, in the library so that it can be fuzzed).

use super::registry;
use clap::Args;
use dart_framework::Params;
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
    let input = std::fs::File::open(&a.input).map_err(|e| format!("{}: {e}", a.input))?;
    dart::block_csv::run_block_csv(&spec, &params, rate_hz, a.seed, input, &a.input, || {
        std::fs::File::create(&a.output).map_err(|e| format!("{}: {e}", a.output))
    })?;
    Ok(ExitCode::SUCCESS)
}
