//! The engine of `dart block KIND --input IN.csv --output OUT.csv`: one block over
//! logged data (the command line is in `src/cli/block_csv.rs`).
//!
//! Input columns are `port.field` leaf names (`imu.gyro.x`); every row is one release
//! of the block at its rate, with every wired input fresh. Output columns likewise,
//! one row per release; an output not written at a release repeats its last value
//! (empty cells before the first write).
//!
//! Cells, by the leaf's type (the same text is written and read back):
//! * floating point: a decimal number (`1.5`, `-2e-3`); `NaN`, `inf` and `-inf` are
//!   accepted (sensor garbage is a legitimate test of a block) and counted in the
//!   [`CsvReport`]; a value beyond `f32`'s range for an `f32` field is an error;
//! * integers: the exact integer (`255`, or an integral number such as `3.0`), within
//!   the field's range;
//! * booleans: `0`/`1` (written so) or `false`/`true`;
//! * byte arrays (`Bytes<N>`, e.g. an SBUS frame): `2N` hexadecimal digits, lower case
//!   when written.
//!
//! An input port is given by all of its columns or none (a missing column is an error,
//! not a zero); a column named twice is an error; a column that names no input port
//! is ignored and listed in the report. Lines are bounded by [`MAX_LINE_BYTES`]
//! (`/dev/zero` as input is an error, not a process that grows to gigabytes); fields
//! are not quoted (every cell is a number or hex digits).

use crate::error::Error;
use dart_framework::block::{BlockSpec, BuildContext};
use dart_framework::msg::{AnySlot, LeafMut, LeafValue, WalkerMut};
use dart_framework::{Io, Params};
use rand::SeedableRng;
use std::io::{Read, Write};

/// Longest input line, bytes (1 MiB: a 660x660 camera frame in hex is 871,200).
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// What a run of [`run_block_csv_report`] saw besides its output.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CsvReport {
    /// Rows processed (one release each).
    pub rows: u64,
    /// Rows with at least one NaN or infinite cell.
    pub non_finite_rows: u64,
    /// Line and column of the first such cell.
    pub first_non_finite: Option<(u64, String)>,
    /// Header columns that name no input port of the block (`t`, a typo...).
    pub ignored_columns: Vec<String>,
}

struct InputPort {
    slot: Box<dyn AnySlot>,
    /// (leaf name, column index)
    columns: Vec<(String, usize)>,
}

/// Ends reads with an error once a line exceeds [`MAX_LINE_BYTES`].
struct LineBound<R> {
    inner: R,
    since_newline: usize,
}

impl<R: Read> Read for LineBound<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            self.since_newline = if b == b'\n' {
                0
            } else {
                self.since_newline + 1
            };
            if self.since_newline > MAX_LINE_BYTES {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!(
                        "a line longer than {} MiB, the most a CSV line may have",
                        MAX_LINE_BYTES >> 20
                    ),
                ));
            }
        }
        Ok(n)
    }
}

/// Sets the leaves of one input port from the cells of a row.
struct SetFromRow<'a> {
    path: Vec<String>,
    columns: &'a [(String, usize)],
    row: &'a csv::StringRecord,
    header: &'a [String],
    non_finite: Option<String>,
    error: Option<String>,
}

fn parse_int(cell: &str) -> Option<i128> {
    cell.parse::<i128>().ok().or_else(|| {
        let f = cell.parse::<f64>().ok()?;
        (f.fract() == 0.0 && f.abs() < 1.7e38).then_some(f as i128)
    })
}

/// Why a cell does not hold a value of its column's leaf (the syntax of the module doc).
#[derive(Debug, PartialEq, thiserror::Error)]
enum CellError {
    #[error("{digits} hexadecimal digits for {bytes} bytes, expected {}", 2 * bytes)]
    HexLength { digits: usize, bytes: usize },
    #[error("not hexadecimal digits")]
    NotHexDigits,
    #[error("`{0}` is not a hex byte")]
    NotHexByte(String),
    #[error("`{0}` is not an integer")]
    NotInteger(String),
    #[error("{value} does not fit {ty}")]
    DoesNotFit { value: i128, ty: &'static str },
    #[error("`{0}` is not a number")]
    NotNumber(String),
    #[error("{0} is beyond the range of f32")]
    BeyondF32(f64),
    #[error("`{0}` is not a boolean (0, 1, false, true)")]
    NotBoolean(String),
}

fn hex_bytes(cell: &str, out: &mut [u8]) -> Result<(), CellError> {
    if cell.len() != 2 * out.len() {
        return Err(CellError::HexLength {
            digits: cell.len(),
            bytes: out.len(),
        });
    }
    for (i, o) in out.iter_mut().enumerate() {
        let pair = cell.get(2 * i..2 * i + 2).ok_or(CellError::NotHexDigits)?;
        *o = u8::from_str_radix(pair, 16).map_err(|_| CellError::NotHexByte(pair.into()))?;
    }
    Ok(())
}

impl SetFromRow<'_> {
    fn set(&mut self, cell: &str, leaf: LeafMut<'_>) -> Result<(), CellError> {
        fn int<T: TryFrom<i128>>(cell: &str, x: &mut T, ty: &'static str) -> Result<(), CellError> {
            let v = parse_int(cell).ok_or_else(|| CellError::NotInteger(cell.into()))?;
            *x = T::try_from(v).map_err(|_| CellError::DoesNotFit { value: v, ty })?;
            Ok(())
        }
        let float = |cell: &str| {
            cell.parse::<f64>()
                .map_err(|_| CellError::NotNumber(cell.into()))
        };
        match leaf {
            LeafMut::F64(x) => *x = float(cell)?,
            LeafMut::F32(x) => {
                let v = float(cell)?;
                let v32 = v as f32;
                if v.is_finite() && !v32.is_finite() {
                    return Err(CellError::BeyondF32(v));
                }
                *x = v32;
            }
            LeafMut::U8(x) => int(cell, x, "u8")?,
            LeafMut::U16(x) => int(cell, x, "u16")?,
            LeafMut::U32(x) => int(cell, x, "u32")?,
            LeafMut::U64(x) => int(cell, x, "u64")?,
            LeafMut::I32(x) => int(cell, x, "i32")?,
            LeafMut::I64(x) => int(cell, x, "i64")?,
            LeafMut::Bool(x) => {
                *x = match cell {
                    "1" | "true" => true,
                    "0" | "false" => false,
                    _ => return Err(CellError::NotBoolean(cell.into())),
                }
            }
            LeafMut::Bytes(b) => hex_bytes(cell, b)?,
        }
        Ok(())
    }
}

impl WalkerMut for SetFromRow<'_> {
    fn enter(&mut self, name: &str) {
        self.path.push(name.to_string());
    }
    fn leave(&mut self) {
        self.path.pop();
    }
    fn leaf(&mut self, leaf: LeafMut<'_>) {
        if self.error.is_some() {
            return;
        }
        let name = self.path.join(".");
        // every column of the port is there (checked with the header)
        let Some(&(_, i)) = self.columns.iter().find(|(c, _)| *c == name) else {
            return;
        };
        let cell = self.row.get(i).unwrap_or("").trim();
        let is_float = matches!(leaf, LeafMut::F64(_) | LeafMut::F32(_));
        match self.set(cell, leaf) {
            Ok(()) => {
                if is_float
                    && self.non_finite.is_none()
                    && cell.parse::<f64>().is_ok_and(|v| !v.is_finite())
                {
                    self.non_finite = Some(self.header[i].clone());
                }
            }
            Err(e) => self.error = Some(format!("column `{}`: {e}", self.header[i])),
        }
    }
}

/// A CSV cell for an output leaf (the syntax of the module doc).
fn cell(v: &LeafValue) -> String {
    match v {
        LeafValue::Float(f) => format!("{f}"),
        LeafValue::Int(i) => format!("{i}"),
        LeafValue::Bool(b) => (if *b { "1" } else { "0" }).to_string(),
        LeafValue::Bytes(b) => b.iter().map(|x| format!("{x:02x}")).collect(),
    }
}

/// Runs a block of kind `spec` with `params` at `rate_hz` over the CSV rows of
/// `input` (named `input_name` in errors) and writes its outputs as CSV to the
/// writer `open_output` gives (called once the input header is accepted). Returns
/// the number of rows processed ([`run_block_csv_report`] tells more).
pub fn run_block_csv<R: Read, W: Write>(
    spec: &BlockSpec,
    params: &Params,
    rate_hz: u32,
    seed: u64,
    input: R,
    input_name: &str,
    open_output: impl FnOnce() -> Result<W, Error>,
) -> Result<u64, Error> {
    run_block_csv_report(spec, params, rate_hz, seed, input, input_name, open_output)
        .map(|r| r.rows)
}

/// [`run_block_csv`], returning what the run saw ([`CsvReport`]). Errors: a bad
/// header or cell is an input error naming line and column; a fault of the block or a
/// failed write is a run error.
pub fn run_block_csv_report<R: Read, W: Write>(
    spec: &BlockSpec,
    params: &Params,
    rate_hz: u32,
    seed: u64,
    input: R,
    input_name: &str,
    open_output: impl FnOnce() -> Result<W, Error>,
) -> Result<CsvReport, Error> {
    let ctx = BuildContext {
        name: spec.kind.to_string(),
        rate_hz,
        base_hz: u64::from(rate_hz),
    };
    let mut blk = (spec.build)(params, &ctx).map_err(Error::input)?;

    let mut rdr = csv::ReaderBuilder::new()
        .quoting(false)
        .from_reader(LineBound {
            inner: input,
            since_newline: 0,
        });
    let header: Vec<String> = rdr
        .headers()
        .map_err(|e| Error::Input(format!("{input_name}:1: {e}")))?
        .iter()
        .map(|h| h.trim().to_string())
        .collect();
    for (i, h) in header.iter().enumerate() {
        if let Some(j) = header[..i].iter().position(|x| x == h) {
            return Err(Error::Input(format!(
                "{input_name}:1: column `{h}` appears twice (columns {} and {})",
                j + 1,
                i + 1
            )));
        }
    }
    let mut report = CsvReport::default();
    let mut used = vec![false; header.len()];
    let mut inputs = Vec::new();
    for p in spec.inputs {
        let prefix = format!("{}.", p.name);
        let wanted = p.msg.columns();
        let mut columns = Vec::new();
        for (i, h) in header.iter().enumerate() {
            let Some(leaf) = h.strip_prefix(&prefix) else {
                continue;
            };
            if !wanted.iter().any(|w| w == leaf) {
                return Err(Error::Input(format!(
                    "{input_name}:1: column `{h}` is not a field of {} (fields: {})",
                    p.msg.name,
                    wanted.join(", ")
                )));
            }
            used[i] = true;
            columns.push((leaf.to_string(), i));
        }
        let all = |w: &[String]| {
            w.iter()
                .map(|c| format!("{prefix}{c}"))
                .collect::<Vec<_>>()
                .join(",")
        };
        if columns.is_empty() {
            if p.required {
                return Err(Error::Input(format!(
                    "{input_name}:1: required input `{}` ({}) needs columns {}",
                    p.name,
                    p.msg.name,
                    all(&wanted)
                )));
            }
            inputs.push(None);
            continue;
        }
        let missing: Vec<String> = wanted
            .iter()
            .filter(|w| !columns.iter().any(|(c, _)| c == *w))
            .cloned()
            .collect();
        if !missing.is_empty() {
            return Err(Error::Input(format!(
                "{input_name}:1: input `{}` ({}) lacks columns {} (an input is given by all of its columns or none)",
                p.name,
                p.msg.name,
                all(&missing)
            )));
        }
        inputs.push(Some(InputPort {
            slot: p.msg.new_slot(),
            columns,
        }));
    }
    report.ignored_columns = header
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(h, _)| h.clone())
        .collect();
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
    let write_err = |e: csv::Error| Error::Run(format!("writing the output: {e}"));
    wtr.write_record(&out_header).map_err(write_err)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut stop = None;
    for (k, rec) in rdr.records().enumerate() {
        let line = k as u64 + 2;
        let rec = rec.map_err(|e| Error::Input(format!("{input_name}:{line}: {e}")))?;
        let mut non_finite = None;
        for port in inputs.iter_mut().flatten() {
            let mut set = SetFromRow {
                path: Vec::new(),
                columns: &port.columns,
                row: &rec,
                header: &header,
                non_finite: None,
                error: None,
            };
            port.slot.fields_mut().walk_mut(&mut set);
            if let Some(e) = set.error {
                return Err(Error::Input(format!("{input_name}:{line}: {e}")));
            }
            non_finite = non_finite.or(set.non_finite);
            port.slot.set_tick(Some(k as u64));
        }
        if let Some(col) = non_finite {
            report.non_finite_rows += 1;
            report.first_non_finite.get_or_insert((line, col));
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
            return Err(Error::Run(format!(
                "{input_name}:{line}: block `{}`: {f}",
                spec.kind
            )));
        }
        let mask = io.written_mask();
        let mut row = Vec::with_capacity(out_header.len());
        for (i, s) in outputs.iter().enumerate() {
            ever[i] |= mask & (1 << i) != 0;
            for (_, v) in s.leaves() {
                row.push(if ever[i] { cell(&v) } else { String::new() });
            }
        }
        wtr.write_record(&row).map_err(write_err)?;
        report.rows += 1;
    }
    wtr.flush()
        .map_err(|e| Error::Run(format!("writing the output: {e}")))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_read_back_what_they_write() {
        assert_eq!(cell(&LeafValue::Bytes(vec![0x0f, 0xa0, 0x00])), "0fa000");
        let mut b = [0u8; 3];
        hex_bytes("0FA000", &mut b).unwrap();
        assert_eq!(b, [0x0f, 0xa0, 0x00]);
        let e = hex_bytes("0fa0", &mut b).unwrap_err();
        assert_eq!(
            e,
            CellError::HexLength {
                digits: 4,
                bytes: 3
            }
        );
        assert_eq!(
            e.to_string(),
            "4 hexadecimal digits for 3 bytes, expected 6"
        );
        let e = hex_bytes("0fa0zz", &mut b).unwrap_err();
        assert_eq!(e.to_string(), "`zz` is not a hex byte");
        // a multi-byte character is not split: no digits there
        assert_eq!(hex_bytes("0éfa0", &mut b), Err(CellError::NotHexDigits));
        // u64 beyond 2^53 is exact
        assert_eq!(
            cell(&LeafValue::Int(u64::MAX.into())),
            "18446744073709551615"
        );
        assert_eq!(parse_int("18446744073709551615"), Some(u64::MAX.into()));
        assert_eq!(parse_int("3.0"), Some(3));
        assert_eq!(parse_int("3.5"), None);
        let x = 0.1f64 + 0.2;
        assert_eq!(cell(&LeafValue::Float(x)).parse::<f64>().unwrap(), x);
    }
}
