//! `dart sim --report DIR`: the samples as CSV and the thesis's plots as PNG:
//! the 3-D trajectory with its set-point (Fig. 5.10) and each axis against its
//! set-point over time (Fig. 5.11).

use super::metrics::Sample;
use plotters::prelude::*;
use std::path::Path;

/// Registers the embedded DejaVu font once (no system fonts needed).
fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Writes the samples as CSV, one row per sample; the error is the csv crate's (its
/// I/O errors included).
pub fn write_csv(path: &Path, samples: &[Sample]) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record([
        "t",
        "truth_x",
        "truth_y",
        "truth_z",
        "truth_psi",
        "estimate_x",
        "estimate_y",
        "estimate_z",
        "estimate_psi",
        "setpoint_x",
        "setpoint_y",
        "setpoint_z",
        "setpoint_psi",
        "estimate_valid",
    ])?;
    for s in samples {
        let v = [
            s.t,
            s.truth.x,
            s.truth.y,
            s.truth.z,
            s.truth_psi,
            s.estimate.x,
            s.estimate.y,
            s.estimate.z,
            s.estimate_psi,
            s.setpoint.x,
            s.setpoint.y,
            s.setpoint.z,
            s.setpoint_psi,
            f64::from(u8::from(s.estimate_valid)),
        ];
        w.write_record(v.iter().map(|x| format!("{x}")))?;
    }
    Ok(w.flush()?)
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(0.05);
    (lo - pad, hi + pad)
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// Fig. 5.10: truth, estimate and set-point in the fixed frame (x, z on the ground, y up).
pub fn plot_3d(path: &Path, samples: &[Sample], title: &str) -> PlotResult {
    fonts();
    let root = BitMapBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let all = || samples.iter().flat_map(|s| [s.truth, s.setpoint]);
    // one scale on the ground plane (x, z); altitude spans at least 1 m, so that a 2 cm
    // wobble does not look like a metre
    let rx = range(all().map(|p| p.x));
    let ry = range(all().map(|p| p.y));
    let rz = range(all().map(|p| p.z));
    let half = [rx, rz]
        .iter()
        .map(|(a, b)| (b - a) / 2.0)
        .fold(0.0, f64::max);
    let centred = |(a, b): (f64, f64), h: f64| ((a + b) / 2.0 - h, (a + b) / 2.0 + h);
    let (x0, x1) = centred(rx, half);
    let (z0, z1) = centred(rz, half);
    let (y0, y1) = centred(ry, ((ry.1 - ry.0) / 2.0).max(0.5));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(20)
        .build_cartesian_3d(x0..x1, y0..y1, z0..z1)?;
    chart.with_projection(|mut p| {
        p.pitch = 0.5;
        p.yaw = 0.7;
        p.scale = 0.85;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .x_formatter(&|v| format!("x {v:.1}"))
        .y_formatter(&|v| format!("y {v:.1}"))
        .z_formatter(&|v| format!("z {v:.1}"))
        .draw()?;
    let line = |f: fn(&Sample) -> nalgebra::Vector3<f64>| {
        samples.iter().map(move |s| {
            let p = f(s);
            (p.x, p.y, p.z)
        })
    };
    chart
        .draw_series(LineSeries::new(line(|s| s.setpoint), BLACK.stroke_width(2)))?
        .label("set-point")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(LineSeries::new(line(|s| s.truth), BLUE.stroke_width(2)))?
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart
        .draw_series(LineSeries::new(line(|s| s.estimate), RED.mix(0.6)))?
        .label("estimate")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Fig. 5.11: x, y, z (m) and yaw (deg) against time, truth and set-point.
pub fn plot_axes(path: &Path, samples: &[Sample]) -> PlotResult {
    fonts();
    let root = BitMapBackend::new(path, (1200, 1200)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((4, 1));
    let t1 = samples.last().map_or(1.0, |s| s.t);
    type Get = fn(&Sample) -> (f64, f64, f64);
    let axes: [(&str, Get); 4] = [
        ("x horizontal (m)", |s| {
            (s.truth.x, s.estimate.x, s.setpoint.x)
        }),
        ("y altitude (m)", |s| {
            (s.truth.y, s.estimate.y, s.setpoint.y)
        }),
        ("z distance (m)", |s| {
            (s.truth.z, s.estimate.z, s.setpoint.z)
        }),
        ("yaw (deg)", |s| {
            (
                s.truth_psi.to_degrees(),
                s.estimate_psi.to_degrees(),
                s.setpoint_psi.to_degrees(),
            )
        }),
    ];
    for (area, (name, get)) in panels.iter().zip(axes) {
        let (lo, hi) = range(samples.iter().flat_map(|s| {
            let (a, _, c) = get(s);
            [a, c]
        }));
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, lo..hi)?;
        chart.configure_mesh().x_desc("t (s)").y_desc(name).draw()?;
        chart.draw_series(LineSeries::new(
            samples.iter().map(|s| (s.t, get(s).2)),
            BLACK.stroke_width(2),
        ))?;
        chart.draw_series(LineSeries::new(
            samples.iter().map(|s| (s.t, get(s).1)),
            RED.mix(0.5),
        ))?;
        chart.draw_series(LineSeries::new(
            samples.iter().map(|s| (s.t, get(s).0)),
            BLUE,
        ))?;
    }
    root.present()?;
    Ok(())
}
