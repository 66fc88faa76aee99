//! `dart block KIND --input IN.csv --output OUT.csv`: one block over logged data (the
//! CSV engine is `dart::block_csv`, in the library so that it can be fuzzed).

use clap::Args;
use dart::load::registry;
use dart::{Error, Exit};
use dart_framework::Params;
use std::path::Path;

#[derive(Args)]
pub struct BlockArgs {
    /// Block kind (see `dart blocks`).
    pub kind: String,
    /// Parameter NAME=VALUE (VALUE in RON syntax), repeatable.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Input CSV: a header of `port.field` columns, one row per release. Cells are
    /// numbers (NaN and inf allowed for floating point), integers, 0/1 for booleans,
    /// hexadecimal digits for byte arrays; an input port needs all of its columns.
    #[arg(long)]
    pub input: String,
    /// Output CSV to write (same cell syntax, readable back as input).
    #[arg(long)]
    pub output: String,
    /// Rate in Hz (default: the kind's default rate).
    #[arg(long)]
    pub rate: Option<u32>,
    /// Seed of the block's random generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Whether `path` names the file `f` is open on (same device and inode).
fn same_file(f: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

pub fn block(a: BlockArgs) -> Result<Exit, Error> {
    let reg = registry()?;
    let spec = *reg.get(&a.kind).ok_or_else(|| {
        let hint = reg
            .suggest(&a.kind)
            .map(|s| format!(" (did you mean `{s}`?)"))
            .unwrap_or_default();
        format!("unknown block kind `{}`{hint}", a.kind)
    })?;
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
    let params = Params::resolve(spec.params, &pairs).map_err(|e| format!("--param: {e}"))?;
    let rate_hz = a.rate.unwrap_or(spec.default_rate);
    if !spec.rates.allows(rate_hz) {
        return Err(Error::Input(format!(
            "--rate {rate_hz}: not allowed for `{}` ({})",
            spec.kind, spec.rates
        )));
    }
    let input = dart_framework::files::open(Path::new(&a.input))
        .map_err(|e| format!("--input {}: {e}", a.input))?;
    if same_file(&input, Path::new(&a.output)) {
        return Err(Error::Input(format!(
            "--output {}: is the input file (it would be emptied before it is read)",
            a.output
        )));
    }
    let output = &a.output;
    let report = dart::block_csv::run_block_csv_report(
        &spec,
        &params,
        rate_hz,
        a.seed,
        std::io::BufReader::new(input),
        &a.input,
        || {
            dart_framework::files::create(Path::new(output))
                .map(std::io::BufWriter::new)
                .map_err(|e| Error::Input(format!("--output {output}: {e}")))
        },
    )?;
    if !report.ignored_columns.is_empty() {
        eprintln!(
            "note: {}: columns {} name no input of `{}`; ignored",
            a.input,
            report.ignored_columns.join(", "),
            spec.kind
        );
    }
    if let Some((line, col)) = &report.first_non_finite {
        eprintln!(
            "warning: {}: {} of {} rows hold NaN or infinite cells (first at line {line}, \
             column `{col}`); the block received them as they are (see its health output)",
            a.input, report.non_finite_rows, report.rows
        );
    }
    eprintln!(
        "{} rows of {} through `{}` at {rate_hz} Hz, written to {output}",
        report.rows, a.input, spec.kind
    );
    Ok(Exit::Ok)
}
