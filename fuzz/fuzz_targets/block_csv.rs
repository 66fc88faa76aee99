//! The CSV reader of `dart block` (src/block_csv.rs): one block of the real registry
//! over arbitrary CSV rows, outputs written to a sink.
//!
//! Input: a control byte choosing the block kind (index into the registry's kinds,
//! sorted by name) and the CSV text. Seeds: a header of every input column of each
//! kind with a few rows of numbers, NaN and junk.
//! Properties: no panic in the reader or in any block fed whatever the CSV holds
//! (NaN, infinities, huge values); an accepted file processes every row.
#![no_main]

use dart_framework::{BlockSpec, Params};
use dart_fuzz::control;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn kinds() -> &'static [(BlockSpec, Params)] {
    static K: OnceLock<Vec<(BlockSpec, Params)>> = OnceLock::new();
    K.get_or_init(|| {
        dart_fuzz::csv_kinds(&dart::registry())
            .into_iter()
            .map(|s| (s, Params::resolve(s.params, &[]).expect("defaults resolve")))
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let (ctl, csv) = control(data);
    let kinds = kinds();
    let (spec, params) = &kinds[usize::from(ctl) % kinds.len()];
    let rows = csv.iter().filter(|&&b| b == b'\n').count() as u64;
    if let Ok(n) =
        dart::block_csv::run_block_csv(spec, params, spec.default_rate, 0, csv, "fuzz.csv", || {
            Ok(std::io::sink())
        })
    {
        assert!(n <= rows + 1, "{n} rows from {rows} lines");
    }
});
