//! `dart sim --compare GRAPH...`: the thesis's comparison of position estimators (4.6.2)
//! in one command. Every variant flies the same scenario with the same seed and
//! options; the table gives, per variant, the corrected sample standard deviation
//! (4.22) of each axis of the error estimate − set-point (the thesis's figure) and of
//! truth − set-point, and one plot shows the estimated altitude and distance of every
//! variant against the set-point (Fig. 4.14, which compares the altitude of FCF-CF,
//! FCF-MF and SCF-MF-2DOF).

use super::metrics::Sample;
use super::{Scenario, SimArgs, Summary, graph_and_scenario, simulate};
use dart::{Error, Exit};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// The comparison table.
pub fn table(runs: &[(Summary, Vec<Sample>)], scenario: Scenario, a: &SimArgs) -> String {
    let mut t = format!(
        "comparison of {} variants, {} scenario, seed {}{} (thesis 4.6.2): corrected sample \
         standard deviation (4.22) of the error\n",
        runs.len(),
        scenario.name(),
        a.seed,
        if a.realism == "ideal" {
            String::new()
        } else {
            format!(", realism {}", a.realism)
        }
    );
    t.push_str(
        "                           estimate - set-point                     truth - set-point\n",
    );
    t.push_str(&format!(
        "{:<26} {:>7} {:>7} {:>7} {:>7}   {:>7} {:>7} {:>7}  {:>8}  {}\n",
        "variant",
        "x (cm)",
        "y (cm)",
        "z (cm)",
        "yaw (°)",
        "x (cm)",
        "y (cm)",
        "z (cm)",
        "RMS (cm)",
        "outcome"
    ));
    for (s, _) in runs {
        if s.samples < 2 {
            // (4.22) needs two samples; no row of NaN
            t.push_str(&format!(
                "{:<26} no tracking statistics yet ({} samples with a valid estimate after \
                 --settle)  {}\n",
                s.graph,
                s.samples,
                if s.completed {
                    "complete"
                } else {
                    "NOT complete"
                }
            ));
            continue;
        }
        let e = &s.sigma_estimate_cm;
        let tr = &s.sigma_truth_cm;
        t.push_str(&format!(
            "{:<26} {:>7.3} {:>7.3} {:>7.3} {:>7.3}   {:>7.3} {:>7.3} {:>7.3}  {:>8.3}  {}\n",
            s.graph,
            e.x,
            e.y,
            e.z,
            s.sigma_estimate_yaw_deg,
            tr.x,
            tr.y,
            tr.z,
            s.estimator_rms_error_cm,
            if s.completed {
                format!("complete, {} samples", s.samples)
            } else {
                format!("NOT complete, {} samples", s.samples)
            }
        ));
    }
    t
}

/// Fig. 4.14 style: estimated altitude (y) and distance (z) of every variant, and the
/// set-point, against time.
pub fn plot(
    path: &Path,
    runs: &[(Summary, Vec<Sample>)],
    title: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    crate::plot_fonts::register();
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let panels = root.split_evenly((2, 1));
    let t1 = runs
        .iter()
        .filter_map(|(_, s)| s.last().map(|x| x.t))
        .fold(1.0, f64::max);
    type Get = fn(&Sample) -> (f64, f64);
    let axes: [(&str, Get); 2] = [
        ("altitude y (m)", |s| (s.estimate.y, s.setpoint.y)),
        ("distance z (m)", |s| (s.estimate.z, s.setpoint.z)),
    ];
    for (area, (name, get)) in panels.iter().zip(axes) {
        // estimates before the first fix (valid = false) are not drawn
        let vals = runs.iter().flat_map(|(_, s)| {
            s.iter().flat_map(|x| {
                let (a, b) = get(x);
                [if x.estimate_valid { a } else { b }, b]
            })
        });
        let (lo, hi) = vals
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo.is_finite() {
            (lo, hi)
        } else {
            (-1.0, 1.0)
        };
        let pad = ((hi - lo) * 0.05).max(0.02);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))?;
        chart.configure_mesh().x_desc("t (s)").y_desc(name).draw()?;
        if let Some((_, s)) = runs.first() {
            chart
                .draw_series(LineSeries::new(
                    s.iter().map(|x| (x.t, get(x).1)),
                    BLACK.stroke_width(2),
                ))?
                .label("set-point")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
        for (i, (summary, s)) in runs.iter().enumerate() {
            let c = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    s.iter()
                        .filter(|x| x.estimate_valid)
                        .map(|x| (x.t, get(x).0)),
                    c.stroke_width(2),
                ))?
                .label(format!("{} (estimate)", summary.graph))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Runs the comparison: the table (or JSON, a list of summaries) on stdout, the plot
/// into `--report DIR/compare.png`, else `compare.png`.
pub fn compare(a: &SimArgs) -> Result<Exit, Error> {
    if a.graph.is_some() {
        return Err(
            "--compare takes the graphs to compare itself: `dart sim --compare A B ...` \
             (without a positional GRAPH)"
                .into(),
        );
    }
    if a.record.is_some() || a.video.is_some() || a.windows || a.foxglove.is_some() {
        return Err(
            "--compare flies several graphs: --record, --video, --windows and --foxglove \
             belong to single runs"
                .into(),
        );
    }
    // one scenario for all: --scenario, else the one every graph flies by itself
    let mut flies: Vec<(String, Scenario)> = Vec::new();
    for g in &a.compare {
        let mut one = a.clone();
        one.graph = Some(g.clone());
        one.compare = Vec::new();
        let (_, s, _) = graph_and_scenario(&one).map_err(|e| match e {
            Error::Input(m) => Error::Input(format!("--compare {g}: {m}")),
            other => other,
        })?;
        flies.push((g.clone(), s));
    }
    let scenario = flies[0].1;
    if let Some((g, s)) = flies.iter().find(|(_, s)| *s != scenario) {
        return Err(Error::Input(format!(
            "--compare: {} flies the {} mission and {g} the {}: compare variants of one \
             mission, or give --scenario",
            flies[0].0,
            scenario.name(),
            s.name()
        )));
    }
    // the report directory must exist before the flights, not fail after them
    if let Some(dir) = &a.report {
        dart::output::create_dir("--report", dir)?;
    }
    let mut runs = Vec::new();
    for g in &a.compare {
        let mut one = a.clone();
        one.graph = Some(g.clone());
        one.compare = Vec::new();
        one.scenario = Some(scenario);
        let (summary, samples) = simulate(&one).map_err(|e| match e {
            Error::Input(m) => Error::Input(format!("--compare {g}: {m}")),
            Error::Run(m) => Error::Run(format!("--compare {g}: {m}")),
            other => other,
        })?;
        runs.push((summary, samples));
    }
    let png: PathBuf = match &a.report {
        Some(dir) => {
            dart::output::create_dir("--report", dir)?;
            dir.join("compare.png")
        }
        None => PathBuf::from("compare.png"),
    };
    let title = format!(
        "{} scenario, seed {}: estimated position against the set-point",
        scenario.name(),
        a.seed
    );
    plot(&png, &runs, &title).map_err(|e| Error::Run(format!("{}: {e}", png.display())))?;
    if a.json {
        let all: Vec<&Summary> = runs.iter().map(|(s, _)| s).collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&all).map_err(Error::run)?
        );
    } else {
        print!("{}", table(&runs, scenario, a));
        println!("plot of altitude and distance written to {}", png.display());
    }
    Ok(if runs.iter().all(|(s, _)| s.completed) {
        Exit::Ok
    } else {
        Exit::Negative
    })
}
