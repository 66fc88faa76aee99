//! The command line's spec parsers: `dart sim --fault KIND@T[+DURATION]`
//! (src/sim/faults.rs, compiled here by path), `--net-faults
//! loss=P,reorder=P,dup=P,delay=Dms` (`dart::hil::link::NetFaults`, of `dart run --sim`
//! and `dart sim-server`) and `--param BLOCK.NAME=VALUE` (`graph::Override`).
//!
//! Input: a control byte (its value modulo 3 chooses the parser), then the arguments,
//! one per line, each parsed as the command line parses one occurrence of the option.
//!
//! Properties: no panic; an accepted `--fault` names a known kind, an onset and a
//! duration that are finite, in [0, 1e6] s and (the duration) not zero; accepted
//! `--net-faults` are probabilities in [0, 1] and a delay in [0, 10] s; an accepted
//! `--param` has a block name without `.` and names without `=`, and printing it back as `BLOCK.NAME=VALUE` parses to the same override.

use crate::support::control;
use dart::hil::link::NetFaults;
use dart_framework::graph::Override;
use std::time::Duration;

#[allow(dead_code, clippy::all)]
#[path = "../../../src/sim/faults.rs"]
mod faults;

pub fn run(data: &[u8]) {
    let (ctl, rest) = control(data);
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    for line in text.lines() {
        match ctl % 3 {
            0 => fault(line),
            1 => net_faults(line),
            _ => param(line),
        }
    }
}

fn fault(s: &str) {
    let Ok(f) = s.parse::<faults::FaultArg>() else {
        return;
    };
    assert!(faults::KINDS.iter().any(|k| k == f.kind), "{s}: {f:?}");
    assert!(
        f.at.is_finite() && (0.0..=1e6).contains(&f.at),
        "{s}: {f:?}"
    );
    if let Some(d) = f.duration {
        assert!(d.is_finite() && d > 0.0 && d <= 1e6, "{s}: {f:?}");
    }
}

fn net_faults(s: &str) {
    let Ok(f) = s.parse::<NetFaults>() else {
        return;
    };
    for p in [f.loss, f.reorder, f.dup] {
        assert!((0.0..=1.0).contains(&p), "{s}: {f:?}");
    }
    assert!(f.delay <= Duration::from_secs(10), "{s}: {f:?}");
}

fn param(s: &str) {
    let Ok(o) = s.parse::<Override>() else {
        return;
    };
    assert!(
        !o.block.contains('.') && !o.param.contains('='),
        "{s}: {o:?}"
    );
    let again: Override = format!("{}.{}={}", o.block, o.param, o.value)
        .parse()
        .unwrap_or_else(|e| panic!("{s}: {o:?} printed back does not parse: {e}"));
    assert_eq!(again, o, "{s}");
}
