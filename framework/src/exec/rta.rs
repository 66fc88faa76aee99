//! Response-time analysis of the rate-monotonic task set of a graph
//! (`dart graph check --rta`).
//!
//! Each rate class is one task (one thread); its blocks run one after the other, so
//! block `b`, the `m`-th of its class, completes after the class's first `m` steps.
//! Classic fixed-priority RTA on one processor, integer nanoseconds (exact ceilings):
//!
//! ```text
//! R_b = C_b' + sum over higher-rate classes j of ceil(R_b / T_j) C_j
//! ```
//!
//! where `C_b'` is the sum of the worst-case step times of `b` and the blocks before it
//! in its class and `C_j` the sum over class `j`. Block `b` meets its LET deadline when
//! `R_b <= D_b`; its margin is `D_b - R_b`. Classes of equal rate do not exist (one
//! thread per rate). On several cores with threads free to migrate the analysis is
//! pessimistic; pinned to one core (`--cpu N`) it is the textbook bound.

use crate::graph::Graph;

/// The verdict for one block.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub block: String,
    pub rate_hz: u32,
    pub wcet_s: f64,
    pub deadline_s: f64,
    /// Worst-case response time, seconds; `None` when the iteration passed the deadline.
    pub response_s: Option<f64>,
    /// Deadline minus response time (negative: missed), seconds.
    pub margin_s: f64,
    pub ok: bool,
}

/// Worst-case response time of a task of computation `c` below the higher-priority
/// tasks `hp` = (period, computation), all in ns; `None` when it exceeds `limit`.
pub fn response_time(c: u64, hp: &[(u64, u64)], limit: u64) -> Option<u64> {
    // saturating: absurd declared wcets must give "misses", not an overflow
    let mut r = hp.iter().fold(c, |a, (_, cj)| a.saturating_add(*cj));
    loop {
        if r > limit {
            return None;
        }
        let next = hp.iter().fold(c, |a, &(t, cj)| {
            a.saturating_add(r.div_ceil(t.max(1)).saturating_mul(cj))
        });
        if next == r {
            return Some(r);
        }
        r = next;
    }
}

/// Analyses `graph` with worst-case step times `wcet_s` (one per block, seconds).
pub fn analyse(graph: &Graph, wcet_s: &[f64]) -> Vec<Verdict> {
    let ns = |s: f64| (s.max(0.0) * 1e9).ceil() as u64;
    let base = graph.time.base_hz as f64;
    let mut rates: Vec<u32> = graph.blocks.iter().map(|b| b.rate_hz).collect();
    rates.sort_unstable_by(|a, b| b.cmp(a));
    rates.dedup();
    let class_c = |r: u32| -> u64 {
        graph
            .blocks
            .iter()
            .zip(wcet_s)
            .filter(|(b, _)| b.rate_hz == r)
            .map(|(_, w)| ns(*w))
            .sum()
    };
    let mut out = Vec::new();
    for (bi, b) in graph.blocks.iter().enumerate() {
        // periods rounded down: at least as many preemptions as the exact periods give
        let hp: Vec<(u64, u64)> = rates
            .iter()
            .filter(|&&r| r > b.rate_hz)
            .map(|&r| ((1e9 / f64::from(r)).floor() as u64, class_c(r)))
            .collect();
        let c_prefix: u64 = graph.blocks[..=bi]
            .iter()
            .zip(wcet_s)
            .filter(|(x, _)| x.rate_hz == b.rate_hz)
            .map(|(_, w)| ns(*w))
            .sum();
        let deadline_s = b.deadline_ticks as f64 / base;
        let d = (deadline_s * 1e9).floor() as u64;
        let r = response_time(c_prefix, &hp, d);
        let response_s = r.map(|r| r as f64 / 1e9);
        out.push(Verdict {
            block: b.name.clone(),
            rate_hz: b.rate_hz,
            wcet_s: wcet_s.get(bi).copied().unwrap_or(0.0),
            deadline_s,
            response_s,
            margin_s: response_s.map_or(f64::NEG_INFINITY, |r| deadline_s - r),
            ok: r.is_some(),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textbook_task_set() {
        // (C, T) = (1, 4), (2, 6), (3, 10), D = T: R1 = 1, R2 = 3, and for task 3
        // R = 3 + 1 + 2 = 6 -> 3 + 2*1 + 1*2 = 7 -> 3 + 2 + 4 = 9 -> 3 + 3 + 4 = 10
        // -> 3 + 3 + 4 = 10 (fixed point), exactly its deadline.
        assert_eq!(response_time(1, &[], 4), Some(1));
        assert_eq!(response_time(2, &[(4, 1)], 6), Some(3));
        assert_eq!(response_time(3, &[(4, 1), (6, 2)], 10), Some(10));
        // one unit more and it misses: 7 -> 4 + 2 + 4 = 10 -> 4 + 3 + 4 = 11 > 10
        assert_eq!(response_time(4, &[(4, 1), (6, 2)], 10), None);
        assert_eq!(response_time(4, &[(4, 1), (6, 2)], 100), Some(11));
        // huge computations saturate instead of overflowing
        assert_eq!(
            response_time(u64::MAX / 2, &[(1, u64::MAX / 2)], u64::MAX - 1),
            None
        );
    }
}
