//! `dart log plot LOG FIELD... -o FILE.png`.

use super::{Decoders, LogFile, PlotArgs, decode};
use dart::{Error, Exit};
use dart_framework::TimeBase;
use dart_framework::msg::LeafValue;
use mcap::records::Record;
use plotters::prelude::*;

/// One plotted leaf: channel, leaf index in its message, label, samples (t s, value).
struct Series {
    topic: String,
    leaf: usize,
    label: String,
    points: Vec<(f64, f64)>,
}

pub fn plot(a: &PlotArgs) -> Result<Exit, Error> {
    // the output must be writable before the log is read (a missing directory, a
    // directory, a FIFO are input errors)
    dart_framework::files::check_seekable_output(&a.output)
        .and_then(|()| dart_framework::files::create(&a.output).map(drop))
        .map_err(|e| Error::Input(format!("-o {}: {e}", a.output.display())))?;
    let f = LogFile::read(&a.log)?;
    let series = collect(&f, &a.fields)?;
    drawable(&series).map_err(|e| Error::Input(format!("{}: {e}", f.path)))?;
    draw(&a.output, &f.path, &series)
        .map_err(|e| Error::Run(format!("-o {}: {e}", a.output.display())))?;
    let n: usize = series.iter().map(|s| s.points.len()).sum();
    println!(
        "plotted {} series ({n} samples) to {}",
        series.len(),
        a.output.display()
    );
    Ok(Exit::Ok)
}

/// The samples of every leaf that `fields` name (`block.port.leaf`, or a prefix of
/// leaves), read from the log.
fn collect(f: &LogFile, fields: &[String]) -> Result<Vec<Series>, String> {
    let meta = f.dart()?;
    let (_, wiring) = meta.load(&f.path)?;
    let time = TimeBase::new(meta.base_hz).map_err(|e| format!("{}: base rate: {e}", f.path))?;
    let mut series = Vec::new();
    for field in fields {
        let ch = wiring
            .channels
            .iter()
            .filter(|c| field == &c.name || field.starts_with(&format!("{}.", c.name)))
            .max_by_key(|c| c.name.len())
            .ok_or_else(|| {
                format!(
                    "`{field}`: no channel of the log's graph is a prefix of it (channels: {})",
                    wiring
                        .channels
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?;
        let rest = field[ch.name.len()..].trim_start_matches('.');
        let columns = ch.msg.columns();
        let picked: Vec<usize> = (0..columns.len())
            .filter(|&i| {
                rest.is_empty() || columns[i] == rest || columns[i].starts_with(&format!("{rest}."))
            })
            .collect();
        if picked.is_empty() {
            return Err(format!(
                "`{field}`: {} ({}) has no field `{rest}` (fields: {})",
                ch.name,
                ch.msg.name,
                columns.join(", ")
            ));
        }
        for i in picked {
            series.push(Series {
                topic: ch.name.clone(),
                leaf: i,
                label: format!("{}.{}", ch.name, columns[i]),
                points: Vec::new(),
            });
        }
    }
    let mut decoders = Decoders::new();
    let bar = f.progress("reading");
    let mut it = f.records()?;
    while let Some(r) = it.next() {
        bar.set(it.consumed());
        match r? {
            Record::Channel(c) if series.iter().any(|s| s.topic == c.topic) => {
                decoders.channel(&f.path, &wiring, c.id, &c.topic)?;
            }
            Record::Message { header, data } => {
                let Some((topic, msg)) = decoders.get(header.channel_id) else {
                    continue;
                };
                let t = time.seconds(time.tick_from_nanos(header.log_time));
                let leaves =
                    decode(*msg, &data).map_err(|e| format!("{}: `{topic}`: {e}", f.path))?;
                for s in series.iter_mut().filter(|s| &s.topic == topic) {
                    let v = match &leaves[s.leaf].1 {
                        LeafValue::Bytes(_) => {
                            return Err(format!("`{}` is a byte buffer: nothing to plot", s.label));
                        }
                        v => v.as_f64(),
                    };
                    s.points.push((t, v));
                }
            }
            _ => {}
        }
    }
    if let Some(s) = series.iter().find(|s| s.points.is_empty()) {
        return Err(format!(
            "`{}`: the log has no message on `{}`",
            s.label, s.topic
        ));
    }
    Ok(series)
}

/// The largest magnitude `dart log plot` draws.
const PLOT_LIMIT: f64 = 1e300;

/// The axis arithmetic (span, margins, tick steps) must stay finite: plotters' mesh
/// never ends on an infinite span, so values beyond [`PLOT_LIMIT`] are refused.
fn drawable(series: &[Series]) -> Result<(), String> {
    for s in series {
        if let Some(v) = s
            .points
            .iter()
            .map(|p| p.1)
            .find(|v| v.is_finite() && v.abs() > PLOT_LIMIT)
        {
            return Err(format!(
                "`{}` has a value {v:e}, beyond ±{PLOT_LIMIT:e}: too large to draw",
                s.label
            ));
        }
    }
    Ok(())
}

fn draw(
    path: &std::path::Path,
    title: &str,
    series: &[Series],
) -> Result<(), Box<dyn std::error::Error>> {
    crate::plot_fonts::register();
    let finite = || {
        series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.1.is_finite())
    };
    let (t0, t1) = finite().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (v0, v1) = finite().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    if !(t0.is_finite() && v0.is_finite()) {
        return Err("no finite sample to plot".into());
    }
    let pad = ((v1 - v0) * 0.05)
        .max(v0.abs().max(v1.abs()) * 1e-9)
        .max(1e-6);
    let t1 = t1.max(t0 + 1e-3);
    let root = BitMapBackend::new(path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, (v0 - pad)..(v1 + pad))?;
    chart.configure_mesh().x_desc("t (s)").draw()?;
    for (i, s) in series.iter().enumerate() {
        let c = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied().filter(|p| p.1.is_finite()),
                c.stroke_width(2),
            ))?
            .label(&s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(points: Vec<(f64, f64)>) -> Vec<Series> {
        vec![Series {
            topic: "a".into(),
            leaf: 0,
            label: "a.x".into(),
            points,
        }]
    }

    #[test]
    fn values_near_the_ends_of_f64_are_refused_and_large_ones_draw() {
        let dir = std::env::temp_dir().join(format!("dart-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("p.png");
        for (a, b) in [(-1e308, 1e308), (-f64::MAX, 0.0), (f64::MAX, f64::MAX)] {
            let e = drawable(&series(vec![(0.0, a), (1.0, b)])).expect_err("drawn");
            assert!(e.contains("too large to draw"), "{a}..{b}: {e}");
        }
        for (a, b) in [(-1e300, 1e300), (1e300, 1e300), (0.0, 1e-300), (-3.0, -3.0)] {
            let _ = std::fs::remove_file(&png);
            let r = draw(
                &png,
                "t",
                &series(vec![(0.0, a), (1.0, b), (2.0, f64::NAN)]),
            );
            assert!(r.is_ok(), "{a}..{b}: {r:?}");
            assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
