//! `dart sim --report DIR`: the samples as CSV and the thesis's plots as PNG:
//! the 3-D trajectory with its set-point and the gates of the simulated world
//! (Fig. 5.10) and each axis against its set-point over time, with the gate crossings
//! (Fig. 5.11); `dart sim --compare`'s altitude and distance of several variants
//! (Fig. 4.14).

use super::metrics::Sample;
use dart_framework::Graph;
use dart_sim::world::{World, q_fixed_marker};
use nalgebra::{UnitQuaternion, Vector3};
use plotters::prelude::*;
use std::path::Path;

/// A gate of the simulated world: the square opening of Fig. 5.1 (centre, heading
/// about +y_fixed, side), fixed frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GateShape {
    pub id: u32,
    pub centre: Vector3<f64>,
    pub q_fixed_gate: UnitQuaternion<f64>,
    pub width: f64,
}

impl GateShape {
    /// The corners of the opening, in order around it.
    pub fn corners(&self) -> [Vector3<f64>; 4] {
        let h = self.width / 2.0;
        [(-h, -h), (h, -h), (h, h), (-h, h)]
            .map(|(x, y)| self.centre + self.q_fixed_gate * Vector3::new(x, y, 0.0))
    }
}

/// The gates of the world of the graph's simulated camera (the first block with a
/// `world` parameter: `marker_camera`, `camera_render`); none without one.
pub fn gates_of(g: &Graph) -> Vec<GateShape> {
    let Some(world) = g
        .blocks
        .iter()
        .find_map(|b| b.params.parse::<World>("world").ok())
    else {
        return Vec::new();
    };
    world
        .gates
        .iter()
        .map(|gate| GateShape {
            id: gate.id,
            centre: Vector3::new(gate.p_fixed.0, gate.p_fixed.1, gate.p_fixed.2),
            q_fixed_gate: q_fixed_marker(gate.psi),
            width: gate.width,
        })
        .collect()
}

/// When the true trajectory passed through a gate's opening: (time s, gate id), in
/// time order. A crossing is a change of side of the gate's plane between two
/// consecutive samples, at a point (linear interpolation) inside the square.
pub fn crossings(samples: &[Sample], gates: &[GateShape]) -> Vec<(f64, u32)> {
    let mut out = Vec::new();
    for g in gates {
        let inv = g.q_fixed_gate.inverse();
        let local = |p: &Vector3<f64>| inv * (p - g.centre);
        for w in samples.windows(2) {
            let (a, b) = (local(&w[0].truth), local(&w[1].truth));
            if (a.z > 0.0) == (b.z > 0.0) {
                continue; // same side (or on the plane at the start: counted before)
            }
            let s = a.z / (a.z - b.z);
            let at = a + (b - a) * s;
            if at.x.abs() <= g.width / 2.0 && at.y.abs() <= g.width / 2.0 {
                out.push((w[0].t + (w[1].t - w[0].t) * s, g.id));
            }
        }
    }
    out.sort_by(|x, y| x.0.total_cmp(&y.0));
    out
}

/// `crossings.csv`: `t_s,gate`, one row per crossing of [`crossings`] (the marks of the
/// axes plot), in time order.
pub fn write_crossings(path: &Path, crossed: &[(f64, u32)]) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(["t_s", "gate"])?;
    for (t, id) in crossed {
        w.write_record([format!("{t:?}"), id.to_string()])?;
    }
    Ok(w.flush()?)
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

/// Fig. 5.10: truth, estimate and set-point in the fixed frame (x, z on the ground, y up),
/// with the openings of the gates.
pub fn plot_3d(path: &Path, samples: &[Sample], title: &str, gates: &[GateShape]) -> PlotResult {
    crate::plot_fonts::register();
    let root = BitMapBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let corners: Vec<Vector3<f64>> = gates.iter().flat_map(|g| g.corners()).collect();
    let all = || {
        samples
            .iter()
            .flat_map(|s| [s.truth, s.setpoint])
            .chain(corners.iter().copied())
    };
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
    let gate_colour = RGBColor(0, 140, 0);
    for (i, g) in gates.iter().enumerate() {
        let c = g.corners();
        let outline = c.iter().chain(&c[..1]).map(|p| (p.x, p.y, p.z));
        let series = chart.draw_series(LineSeries::new(outline, gate_colour.stroke_width(3)))?;
        if i == 0 {
            series
                .label("gates")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], gate_colour));
        }
        let top = g.centre + g.q_fixed_gate * Vector3::new(0.0, g.width / 2.0 + 0.15, 0.0);
        chart.draw_series(std::iter::once(Text::new(
            format!("gate {}", g.id),
            (top.x, top.y, top.z),
            ("sans-serif", 16).into_font().color(&gate_colour),
        )))?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Fig. 5.11: x, y, z (m) and yaw (deg) against time, truth, estimate and set-point,
/// with a legend and a vertical line at each gate crossing.
pub fn plot_axes(path: &Path, samples: &[Sample], crossed: &[(f64, u32)]) -> PlotResult {
    crate::plot_fonts::register();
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
        let gate_colour = RGBColor(0, 140, 0);
        for (k, (t, id)) in crossed.iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(
                [(*t, lo), (*t, hi)],
                gate_colour.stroke_width(1),
            ))?;
            if k == 0 {
                s.label("gate crossed")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], gate_colour));
            }
            chart.draw_series(std::iter::once(Text::new(
                format!("gate {id}"),
                (*t, hi),
                ("sans-serif", 14).into_font().color(&gate_colour),
            )))?;
        }
        chart
            .draw_series(LineSeries::new(
                samples.iter().map(|s| (s.t, get(s).2)),
                BLACK.stroke_width(2),
            ))?
            .label("set-point")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .draw_series(LineSeries::new(
                samples.iter().map(|s| (s.t, get(s).1)),
                RED.mix(0.5),
            ))?
            .label("estimate")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .draw_series(LineSeries::new(
                samples.iter().map(|s| (s.t, get(s).0)),
                BLUE,
            ))?
            .label("truth")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, p: Vector3<f64>) -> Sample {
        Sample {
            t,
            truth: p,
            truth_psi: 0.0,
            estimate: p,
            estimate_psi: 0.0,
            setpoint: p,
            setpoint_psi: 0.0,
            estimate_valid: true,
        }
    }

    #[test]
    fn crossings_are_where_the_path_goes_through_the_opening() {
        // a gate at z = -5 facing +z, turned 0.4 rad, 1 m wide
        let g = GateShape {
            id: 7,
            centre: Vector3::new(0.0, 1.0, -5.0),
            q_fixed_gate: q_fixed_marker(0.4),
            width: 1.0,
        };
        // corners: 0.5 m from the centre along both axes of the gate plane
        for c in g.corners() {
            let l = g.q_fixed_gate.inverse() * (c - g.centre);
            assert!((l.x.abs() - 0.5).abs() < 1e-12 && (l.y.abs() - 0.5).abs() < 1e-12);
            assert!(l.z.abs() < 1e-12);
        }
        // straight along -z at 1 m/s from z = 0 through the centre: the gate plane
        // (tilted by 0.4 rad about y, through the centre) is met at z = -5, t = 5 s
        let line: Vec<Sample> = (0..=100)
            .map(|k| {
                let t = f64::from(k) * 0.1;
                at(t, Vector3::new(0.0, 1.0, -t))
            })
            .collect();
        let c = crossings(&line, &[g]);
        assert_eq!(c.len(), 1);
        assert!((c[0].0 - 5.0).abs() < 1e-9, "{c:?}");
        assert_eq!(c[0].1, 7);
        // the same path 2 m to the side passes the plane outside the opening
        let beside: Vec<Sample> = line
            .iter()
            .map(|s| at(s.t, s.truth + Vector3::new(2.0, 0.0, 0.0)))
            .collect();
        assert!(crossings(&beside, &[g]).is_empty());
        // back and forth through it: two crossings, in time order
        let mut back = line.clone();
        back.extend(line.iter().rev().map(|s| at(20.0 - s.t, s.truth)));
        let c = crossings(&back, &[g]);
        assert_eq!(c.len(), 2, "{c:?}");
        assert!((c[1].0 - 15.0).abs() < 1e-9, "{c:?}");
    }
}
