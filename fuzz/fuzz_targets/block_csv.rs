//! The CSV reader of `dart block` (src/block_csv.rs): one block of the real registry
//! over arbitrary CSV rows, outputs written to a sink.
//!
//! Input: a control byte choosing the block kind (`dart_fuzz::csv_kinds`, sorted by
//! name), then lines `@NAME=VALUE` (the `--param` options, resolved as `dart block`
//! does), then the CSV text. Seeds: a header of every input column of each kind with
//! a few rows of numbers, NaN and huge values.
//! Properties: no panic in the reader or in any block fed whatever the CSV holds
//! (NaN, infinities, huge values); an accepted file processes at most one release
//! per line.
#![no_main]

use dart_framework::{BlockSpec, Params};
use dart_fuzz::control;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn kinds() -> &'static [BlockSpec] {
    static K: OnceLock<Vec<BlockSpec>> = OnceLock::new();
    K.get_or_init(|| dart_fuzz::csv_kinds(&dart::registry()))
}

fuzz_target!(|data: &[u8]| {
    let (ctl, mut csv) = control(data);
    let kinds = kinds();
    let spec = &kinds[usize::from(ctl) % kinds.len()];
    let mut given = Vec::new();
    while let Some(rest) = csv.strip_prefix(b"@") {
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        let Ok(line) = std::str::from_utf8(&rest[..end]) else {
            return;
        };
        // as `dart block --param NAME=VALUE` splits it
        let Some((n, v)) = line.split_once('=') else {
            return;
        };
        given.push((n.trim(), v.trim()));
        csv = rest.get(end + 1..).unwrap_or(&[]);
    }
    let Ok(params) = Params::resolve(spec.params, &given) else {
        return;
    };
    // the csv crate ends a record at \n, \r or \r\n
    let rows = csv.iter().filter(|&&b| b == b'\n' || b == b'\r').count() as u64;
    if let Ok(n) =
        dart::block_csv::run_block_csv(spec, &params, spec.default_rate, 0, csv, "fuzz.csv", || {
            Ok(std::io::sink())
        })
    {
        assert!(n <= rows + 1, "{n} rows from {rows} lines");
    }
});
