//! `dart sim --monte-carlo N` (issue 15, docs/monte_carlo.md): N simulated missions with
//! the seeds `--seed`, `--seed`+1, ..., `--seed`+N−1, every other option of `dart sim`
//! applying to each, flown `--jobs` at a time; then, per axis (x, y, z, yaw), the p50,
//! p95 and max over the missions of the corrected sample standard deviation (4.22) of
//! estimate − set-point and of truth − set-point, the completion rate with `dart sim`'s
//! criterion (the mission status says complete *and* the drone ends within 0.5 m of its
//! set-point), and the seeds that did not complete with how their flight ended.
//!
//! Every random draw of a run (sensor noise, dropouts, disturbances) comes from the
//! seeded generator of its blocks, so a run is a function of its seed: each mission is
//! exactly the flight of `dart sim --seed K` with the same options, and its summary
//! (`--json`: `runs[].summary`) equals what that command prints, but for the wall time.
//! The results are kept by seed, not by the order the workers finish in, so the table
//! does not depend on `--jobs`. Only the per-run summaries are kept (each worker drops
//! a flight's samples once its summary is made), so memory does not grow with the
//! length of the missions, and N is bounded by [`MAX_MISSIONS`].
//!
//! Percentiles are linear interpolation between closest ranks, numpy's default
//! (`numpy.percentile(..., method="linear")`), definition 7 of R. J. Hyndman and
//! Y. Fan, "Sample quantiles in statistical packages", The American Statistician
//! 50(4), 1996, pp. 361-365: see [`percentile`].

use super::metrics::Tracker;
use super::{SimArgs, Summary, simulate};
use dart::{Error, Exit};
use dart_framework::exec::RunEnd;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The largest `--monte-carlo N`: 100 000 missions are hours of computing and tens of MB
/// of `--json` already; more is a typing error, not a study (split it by `--seed`).
pub const MAX_MISSIONS: u64 = 100_000;

/// The largest `--jobs`: more threads than this only share the same cores.
pub const MAX_JOBS: usize = 256;

/// The completion criterion, as the table and the JSON state it.
const CRITERION: &str =
    "the mission status reported complete and the drone ended within 0.5 m of its set-point";

/// The percentile definition, as the table and the JSON state it.
const METHOD: &str = "linear interpolation between closest ranks (numpy's default, \
                      Hyndman & Fan 1996 definition 7)";

/// How a flight ended, beyond its summary's figures: what names the end of a mission
/// that did not complete.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct End {
    /// The mission status reported complete.
    pub mission_complete: bool,
    /// A block stopped the run (lockstep `RunEnd::Stopped`): its reason.
    pub stopped: Option<String>,
    /// Distance between truth and set-point at the last sample, m (`None`: no sample).
    pub final_distance_m: Option<f64>,
}

impl End {
    pub(crate) fn of(tracker: &Tracker, end: &RunEnd) -> Self {
        Self {
            mission_complete: tracker.status.complete,
            stopped: match end {
                RunEnd::Stopped { reason, .. } => Some(reason.clone()),
                _ => None,
            },
            final_distance_m: tracker
                .samples
                .last()
                .map(|s| (s.truth - s.setpoint).norm()),
        }
    }
}

/// Why the mission of `s` did not complete (`complete` when it did): how the run ended,
/// then what each `--fault` led to and any ground contact.
pub fn end_reason(s: &Summary) -> String {
    if s.completed {
        return "complete".to_string();
    }
    let e = &s.end;
    let mut r = if let Some(why) = &e.stopped {
        format!("stopped at {:.1} s: {why}", s.sim_seconds)
    } else if e.mission_complete {
        match e.final_distance_m {
            Some(d) if d.is_finite() => format!(
                "mission reported complete but the drone ended {d:.2} m from its set-point \
                 (more than 0.5 m)"
            ),
            _ => "mission reported complete but the drone's state is not finite".to_string(),
        }
    } else {
        format!(
            "mission not complete when the run ended at {:.1} s; gates crossed {:?}",
            s.sim_seconds, s.gates_crossed
        )
    };
    for f in &s.faults {
        r.push_str(&format!(
            "; {} at {} s: {}",
            f.kind,
            dart::error::num(f.at_s),
            if f.actions.is_empty() {
                "no action seen".to_string()
            } else {
                f.actions.join(", ")
            }
        ));
    }
    if let Some(t) = s.faults.iter().find_map(|f| f.ground_contact_at_s) {
        r.push_str(&format!("; ground contact at {t:.1} s"));
    }
    r
}

/// The `p`-quantile (`p` in [0, 1]) of `sorted` (ascending, finite, not empty) by
/// linear interpolation between closest ranks, numpy's default and Hyndman & Fan's
/// definition 7: with h = (n − 1)·p and j = ⌊h⌋ (0-based ranks),
/// Q(p) = x_j + (h − j)·(x_{j+1} − x_j). As numpy (`_lerp`), the weight above one half
/// is taken from the upper rank, x_{j+1} − (1 − (h − j))·(x_{j+1} − x_j), so that
/// Q is monotone in p in floating point. NaN for an empty set.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let j = (h.floor() as usize).min(n - 1);
    let t = h - j as f64;
    let (a, b) = (sorted[j], sorted[(j + 1).min(n - 1)]);
    let d = b - a;
    if t >= 0.5 {
        b - d * (1.0 - t)
    } else {
        a + d * t
    }
}

/// p50, p95 and max of one figure over the missions.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Spread {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

impl Spread {
    /// Of `values` (finite; NaN when there are none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().collect();
        v.sort_by(f64::total_cmp);
        Self {
            p50: percentile(&v, 0.50),
            p95: percentile(&v, 0.95),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct XyzSpread {
    pub x: Spread,
    pub y: Spread,
    pub z: Spread,
}

/// One mission of the study (`--json`: `runs`).
#[derive(serde::Serialize)]
pub struct Run {
    pub seed: u64,
    pub completed: bool,
    /// `complete`, or why not ([`end_reason`]), or the run's error.
    pub end: String,
    /// What `dart sim --seed SEED --json` prints (`null` when the run failed).
    pub summary: Option<Summary>,
}

/// A mission that did not complete.
#[derive(Clone, Debug, serde::Serialize)]
pub struct NotCompleted {
    pub seed: u64,
    pub reason: String,
}

/// The study (`--json`).
#[derive(serde::Serialize)]
pub struct Study {
    pub missions: u64,
    pub first_seed: u64,
    pub last_seed: u64,
    pub graph: Option<String>,
    pub completed: u64,
    pub completion_rate: f64,
    pub completion_criterion: &'static str,
    pub percentile_method: &'static str,
    /// Missions whose σ are in the percentiles: at least 2 samples and every σ finite.
    pub missions_with_statistics: usize,
    pub sigma_estimate_cm: XyzSpread,
    pub sigma_estimate_yaw_deg: Spread,
    pub sigma_truth_cm: XyzSpread,
    pub sigma_truth_yaw_deg: Spread,
    pub estimator_rms_error_cm: Spread,
    pub not_completed: Vec<NotCompleted>,
    pub runs: Vec<Run>,
    /// Not part of the results: they vary from one computer (and `--jobs`) to another.
    pub jobs: usize,
    pub wall_seconds: f64,
}

/// The σ of a summary, in the order of the table, when it has statistics.
fn sigmas(s: &Summary) -> Option<[f64; 9]> {
    let v = [
        s.sigma_estimate_cm.x,
        s.sigma_estimate_cm.y,
        s.sigma_estimate_cm.z,
        s.sigma_estimate_yaw_deg,
        s.sigma_truth_cm.x,
        s.sigma_truth_cm.y,
        s.sigma_truth_cm.z,
        s.sigma_truth_yaw_deg,
        s.estimator_rms_error_cm,
    ];
    (s.samples >= 2 && v.iter().all(|x| x.is_finite())).then_some(v)
}

impl Study {
    /// The study of `runs` (in seed order).
    pub fn of(runs: Vec<Run>, first_seed: u64, jobs: usize, wall_seconds: f64) -> Self {
        let n = runs.len() as u64;
        let stats: Vec<[f64; 9]> = runs
            .iter()
            .filter_map(|r| r.summary.as_ref().and_then(sigmas))
            .collect();
        let col = |i: usize| Spread::of(stats.iter().map(|v| v[i]));
        let completed = runs.iter().filter(|r| r.completed).count() as u64;
        Self {
            missions: n,
            first_seed,
            last_seed: first_seed + n.saturating_sub(1),
            graph: runs
                .iter()
                .find_map(|r| r.summary.as_ref().map(|s| s.graph.clone())),
            completed,
            completion_rate: if n == 0 {
                f64::NAN
            } else {
                completed as f64 / n as f64
            },
            completion_criterion: CRITERION,
            percentile_method: METHOD,
            missions_with_statistics: stats.len(),
            sigma_estimate_cm: XyzSpread {
                x: col(0),
                y: col(1),
                z: col(2),
            },
            sigma_estimate_yaw_deg: col(3),
            sigma_truth_cm: XyzSpread {
                x: col(4),
                y: col(5),
                z: col(6),
            },
            sigma_truth_yaw_deg: col(7),
            estimator_rms_error_cm: col(8),
            not_completed: runs
                .iter()
                .filter(|r| !r.completed)
                .map(|r| NotCompleted {
                    seed: r.seed,
                    reason: r.end.clone(),
                })
                .collect(),
            runs,
            jobs,
            wall_seconds,
        }
    }

    /// The table (no wall time: the same whatever `--jobs`).
    pub fn table(&self) -> String {
        let mut t = format!(
            "Monte-Carlo: {} missions of {}, seeds {} to {}\n",
            self.missions,
            self.graph.as_deref().unwrap_or("(no run flew)"),
            self.first_seed,
            self.last_seed
        );
        t.push_str(&format!(
            "completed: {}/{} ({:.1} %): {CRITERION}\n\n",
            self.completed,
            self.missions,
            100.0 * self.completion_rate
        ));
        if self.missions_with_statistics == 0 {
            t.push_str(
                "no tracking statistics: no mission had 2 samples with a valid estimate \
                 after --settle (the standard deviation (4.22) needs 2)\n",
            );
        } else {
            t.push_str(&format!(
                "standard deviation of the tracking error (4.22) over the {} missions with \
                 statistics;\npercentiles by {METHOD}\n",
                self.missions_with_statistics
            ));
            t.push_str(
                "                   estimate - setpoint            truth - setpoint\n\
                 axis                  p50      p95      max        p50      p95      max\n",
            );
            let row = |name: &str, e: &Spread, tr: &Spread| {
                format!(
                    "{name:<15} {:>8.3} {:>8.3} {:>8.3}   {:>8.3} {:>8.3} {:>8.3}\n",
                    e.p50, e.p95, e.max, tr.p50, tr.p95, tr.max
                )
            };
            let (e, tr) = (&self.sigma_estimate_cm, &self.sigma_truth_cm);
            t.push_str(&row("x horiz. (cm)", &e.x, &tr.x));
            t.push_str(&row("y alt. (cm)", &e.y, &tr.y));
            t.push_str(&row("z dist. (cm)", &e.z, &tr.z));
            t.push_str(&row(
                "yaw (deg)",
                &self.sigma_estimate_yaw_deg,
                &self.sigma_truth_yaw_deg,
            ));
            let r = &self.estimator_rms_error_cm;
            t.push_str(&format!(
                "estimator RMS error against truth (cm): p50 {:.3}, p95 {:.3}, max {:.3}\n",
                r.p50, r.p95, r.max
            ));
        }
        if !self.not_completed.is_empty() {
            t.push_str(&format!(
                "\nnot completed ({}):\n",
                self.not_completed.len()
            ));
            for f in &self.not_completed {
                t.push_str(&format!("  seed {}: {}\n", f.seed, f.reason));
            }
        }
        t
    }
}

/// Options that make no sense for many missions at once: (set, flag, why).
fn incompatible(a: &SimArgs) -> Option<(&'static str, &'static str)> {
    let one = "it keeps per-mission summaries only; fly the mission of interest alone with \
               `dart sim --seed K`";
    [
        (a.record.is_some(), "--record", one),
        (a.report.is_some(), "--report", one),
        (a.video.is_some(), "--video", one),
        (a.windows, "--windows", one),
        (a.foxglove.is_some(), "--foxglove", one),
        (
            a.realtime,
            "--realtime",
            "a Monte-Carlo study is lockstep: a paced run is one mission at the speed of \
             the wall clock, and only reproducible when every deadline is met",
        ),
        (
            !a.compare.is_empty(),
            "--compare",
            "fly one study per graph (`dart sim GRAPH --monte-carlo N`)",
        ),
    ]
    .into_iter()
    .find_map(|(set, flag, why)| set.then_some((flag, why)))
}

/// Checks the study's options: the number of worker threads, or an error naming the flag.
fn check(a: &SimArgs, n: u64) -> Result<usize, Error> {
    if let Some((flag, why)) = incompatible(a) {
        return Err(Error::Input(format!(
            "--monte-carlo cannot be used with {flag}: {why}"
        )));
    }
    if n == 0 {
        return Err(Error::Input(
            "--monte-carlo 0: a study needs at least one mission".into(),
        ));
    }
    if n > MAX_MISSIONS {
        return Err(Error::Input(format!(
            "--monte-carlo {n}: at most {MAX_MISSIONS} missions (split a larger study \
             into several with --seed)"
        )));
    }
    if a.seed.checked_add(n - 1).is_none() {
        return Err(Error::Input(format!(
            "--monte-carlo {n} with --seed {}: the last seed, --seed + N - 1, would be \
             past the largest seed, {}",
            a.seed,
            u64::MAX
        )));
    }
    let jobs = match a.jobs {
        Some(0) => {
            return Err(Error::Input(
                "--jobs 0: at least one mission must fly at a time".into(),
            ));
        }
        Some(j) if j > MAX_JOBS => {
            return Err(Error::Input(format!(
                "--jobs {j}: at most {MAX_JOBS} (this computer has {} cores)",
                available()
            )));
        }
        Some(j) => j,
        None => available(),
    };
    Ok(jobs.min(n as usize))
}

fn available() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// One mission: the flight of `dart sim --seed SEED` with the study's other options.
fn fly(a: &SimArgs, seed: u64) -> Result<Summary, Error> {
    let mut one = a.clone();
    one.seed = seed;
    one.monte_carlo = None;
    one.jobs = None;
    // no progress bar per mission (`simulate` shows one unless --json; the study has its
    // own); nothing else of a lockstep flight reads --json
    one.json = true;
    // the samples are dropped here: the study keeps summaries only
    simulate(&one).map(|(summary, _samples)| summary)
}

/// Flies the missions of seeds `a.seed .. a.seed + n` on `jobs` threads: the runs in
/// seed order, or the first (lowest seed) error that is not the run's own (a bad option
/// or graph: the same for every seed, so the study stops).
pub fn fly_all(a: &SimArgs, n: u64, jobs: usize) -> Result<Vec<Run>, Error> {
    let n = n as usize;
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let bar = (std::io::stderr().is_terminal() && n > 1).then(|| {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} mission {pos}/{len} {wide_bar} {elapsed} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut runs: Vec<Option<Run>> = (0..n).map(|_| None).collect();
    let mut fatal: Option<(usize, Error)> = None;
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::channel();
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, stop) = (&next, &stop);
            s.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let r = fly(a, a.seed + i as u64);
                    if tx.send((i, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, r) in rx {
            let seed = a.seed + i as u64;
            runs[i] = match r {
                Ok(s) => Some(Run {
                    seed,
                    completed: s.completed,
                    end: end_reason(&s),
                    summary: Some(s),
                }),
                // the flight started and failed (a block fault): this seed's outcome
                Err(Error::Run(m)) => Some(Run {
                    seed,
                    completed: false,
                    end: format!("run failed: {m}"),
                    summary: None,
                }),
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    if fatal.as_ref().is_none_or(|(j, _)| i < *j) {
                        fatal = Some((i, e));
                    }
                    None
                }
            };
            if let Some(b) = &bar {
                b.inc(1);
            }
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if let Some((_, e)) = fatal {
        return Err(e);
    }
    // every index below n was taken by a worker and answered (none stops without fatal)
    Ok(runs.into_iter().flatten().collect())
}

/// `dart sim --monte-carlo N`: exit status 0 when every mission completed, 1 otherwise.
pub fn monte_carlo(a: &SimArgs, n: u64) -> Result<Exit, Error> {
    let jobs = check(a, n)?;
    let wall = std::time::Instant::now();
    let runs = fly_all(a, n, jobs)?;
    let wall_s = wall.elapsed().as_secs_f64();
    let study = Study::of(runs, a.seed, jobs, wall_s);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&study).map_err(Error::run)?
        );
    } else {
        print!("{}", study.table());
        // on stderr: the table on stdout is the same whatever --jobs
        eprintln!(
            "{} missions in {wall_s:.1} s of wall time, {jobs} at a time",
            study.missions
        );
    }
    Ok(if study.completed == study.missions {
        Exit::Ok
    } else {
        Exit::Negative
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_hand_computed_sets() {
        // one value: every percentile is it
        assert_eq!(percentile(&[3.5], 0.5), 3.5);
        assert_eq!(percentile(&[3.5], 0.95), 3.5);
        // [1, 2, 3, 4]: h = 3p; p50 -> h 1.5 -> 2 + 0.5 (3 - 2) = 2.5;
        // p95 -> h 2.85 -> 3 + 0.85 (4 - 3) = 3.85; p0 and p100 the ends
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.5), 2.5);
        assert!((percentile(&v, 0.95) - 3.85).abs() < 1e-15);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 1.0), 4.0);
        // odd count: the median is the middle value
        assert_eq!(percentile(&[10.0, 20.0, 30.0, 40.0, 50.0], 0.5), 30.0);
        // 0..=100: the p-th percentile is p itself (h = 100 p lands on a rank)
        let w: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(percentile(&w, 0.5), 50.0);
        assert!((percentile(&w, 0.95) - 95.0).abs() < 1e-12);
        assert!(percentile(&[], 0.5).is_nan());
        // two values: p95 lies 95 % of the way
        assert!((percentile(&[0.0, 2.0], 0.95) - 1.9).abs() < 1e-15);
    }

    /// numpy 1.24.2, `numpy.percentile(v, [50, 95])` (its default method, "linear"),
    /// printed with `repr` (17 significant digits).
    #[test]
    fn percentiles_match_numpy() {
        let cases: [(&[f64], f64, f64); 5] = [
            // n 7: h95 = 5.7
            (
                &[4.144, 1.944, 4.319, 2.217, 5.35, 4.01, 1.77],
                4.01,
                5.040699999999999,
            ),
            // n 11: h95 = 9.5
            (
                &[0.3, 0.1, 0.7, 0.2, 0.9, 0.5, 0.8, 0.4, 0.6, 1.0, 0.05],
                0.5,
                0.95,
            ),
            // n 6: h50 = 2.5, h95 = 4.75
            (&[1e-3, 7.5, 2.25, 3.125, 100.0, 42.0], 5.3125, 85.5),
            // n 14: h50 = 6.5, h95 = 12.35
            (
                &[
                    2.71,
                    0.5772,
                    1.41,
                    3.25,
                    1.618033988,
                    0.61,
                    2.35,
                    1.202056903,
                    0.915965594,
                    4.669201609,
                    2.502907875,
                    1.732,
                    0.37,
                    9.869604401,
                ],
                1.675016994,
                6.489342586199998,
            ),
            // n 22: h50 = 10.5, h95 = 19.95
            (
                &[
                    1.12, 0.7, 3.46, 1.11, 1.31, 0.69, 3.55, 0.31, 0.43, 0.56, 0.51, 0.82, 2.2,
                    2.64, 0.66, 1.95, 2.65, 0.12, 0.15, 2.63, 0.08, 5.0,
                ],
                0.9650000000000001,
                3.5454999999999997,
            ),
        ];
        for (v, p50, p95) in cases {
            let s = Spread::of(v.iter().copied());
            // numpy's own lerp, so the same bits up to the last place
            assert!(
                (s.p50 - p50).abs() <= 4.0 * f64::EPSILON * p50,
                "{v:?}: {s:?}"
            );
            assert!(
                (s.p95 - p95).abs() <= 4.0 * f64::EPSILON * p95,
                "{v:?}: {s:?}"
            );
            assert_eq!(s.max, v.iter().copied().fold(f64::MIN, f64::max));
        }
    }

    /// A summary with truth x σ `x` (the other σ 1), `samples` samples.
    fn summary(seed: u64, completed: bool, x: f64, samples: usize, end: End) -> Summary {
        let xyz = |x| super::super::Xyz { x, y: 1.0, z: 1.0 };
        Summary {
            completed,
            gates_crossed: vec![0],
            sigma_truth_cm: xyz(x),
            sigma_truth_yaw_deg: 1.0,
            sigma_estimate_cm: xyz(2.0 * x),
            sigma_estimate_yaw_deg: 1.0,
            estimator_rms_error_cm: 1.0,
            sim_seconds: 30.0,
            wall_seconds: 0.1,
            samples,
            graph: "g.ron".into(),
            seed,
            realism: "ideal".into(),
            faults: Vec::new(),
            end,
            live_view: None,
        }
    }

    fn run(s: Summary) -> Run {
        Run {
            seed: s.seed,
            completed: s.completed,
            end: end_reason(&s),
            summary: Some(s),
        }
    }

    #[test]
    fn a_study_counts_completions_names_failures_and_skips_runs_without_statistics() {
        let done = End {
            mission_complete: true,
            stopped: None,
            final_distance_m: Some(0.1),
        };
        let runs = vec![
            run(summary(10, true, 1.0, 100, done.clone())),
            // did not finish: no statistics either (one sample), so not in the spread
            run(summary(11, false, f64::NAN, 1, End::default())),
            run(summary(12, true, 3.0, 100, done)),
            // "complete", but 0.8 m away at the end
            run(summary(
                13,
                false,
                2.0,
                100,
                End {
                    mission_complete: true,
                    stopped: None,
                    final_distance_m: Some(0.8),
                },
            )),
            run(summary(
                14,
                false,
                5.0,
                100,
                End {
                    stopped: Some("planner: done".into()),
                    ..End::default()
                },
            )),
            Run {
                seed: 15,
                completed: false,
                end: "run failed: a fault".into(),
                summary: None,
            },
        ];
        let s = Study::of(runs, 10, 2, 1.0);
        assert_eq!((s.missions, s.completed, s.last_seed), (6, 2, 15));
        assert_eq!(s.completion_rate, 2.0 / 6.0);
        assert_eq!(s.missions_with_statistics, 4);
        // truth x over {1, 3, 2, 5}: sorted 1 2 3 5, p50 at h 1.5 = 2.5,
        // p95 at h 2.85 = 3 + 0.85 * 2 = 4.7; the estimate row is twice that
        assert_eq!(s.sigma_truth_cm.x.p50, 2.5);
        assert!((s.sigma_truth_cm.x.p95 - 4.7).abs() < 1e-12);
        assert_eq!(s.sigma_truth_cm.x.max, 5.0);
        assert_eq!(s.sigma_estimate_cm.x.p50, 5.0);
        assert_eq!(s.sigma_truth_cm.y.max, 1.0);
        let failed: Vec<(u64, &str)> = s
            .not_completed
            .iter()
            .map(|f| (f.seed, f.reason.as_str()))
            .collect();
        assert_eq!(
            failed,
            [
                (
                    11,
                    "mission not complete when the run ended at 30.0 s; gates crossed [0]"
                ),
                (
                    13,
                    "mission reported complete but the drone ended 0.80 m from its set-point \
                     (more than 0.5 m)"
                ),
                (14, "stopped at 30.0 s: planner: done"),
                (15, "run failed: a fault"),
            ]
        );
        let t = s.table();
        assert!(t.contains("completed: 2/6 (33.3 %)"), "{t}");
        assert!(t.contains("over the 4 missions with statistics"), "{t}");
        assert!(
            t.contains("\nnot completed (4):\n  seed 11: mission not complete"),
            "{t}"
        );
        // no statistics at all: said, not NaN
        let s = Study::of(
            vec![run(summary(1, false, f64::NAN, 0, End::default()))],
            1,
            1,
            0.0,
        );
        assert!(s.sigma_truth_cm.x.p50.is_nan());
        let t = s.table();
        assert!(
            t.contains("no tracking statistics") && !t.contains("NaN"),
            "{t}"
        );
    }

    #[test]
    fn percentiles_are_monotone_in_p() {
        let v = [0.1, 0.1 + 1e-16, 0.3, 7.0, 7.0, 1e6];
        let mut last = f64::MIN;
        for i in 0..=1000 {
            let q = percentile(&v, f64::from(i) / 1000.0);
            assert!(q >= last, "p {}: {q} < {last}", i);
            last = q;
        }
    }
}
