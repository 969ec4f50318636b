//! The paper's figures (A) and (B) of each experiment: paths, and error norm over time.

use formation::experiment::Experiment;
use formation::metrics::mean_error_series;
use formation::sim::Record;
use plotters::prelude::*;
use std::path::Path;

const W: u32 = 1000;
const H: u32 = 800;

fn colour(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    P[i % P.len()]
}

fn io_err<E: std::fmt::Display>(e: E) -> std::io::Error {
    std::io::Error::other(format!("plot: {e}"))
}

/// Draws into an RGB buffer and writes it as PNG through `write_atomic`.
fn render(
    dir: &Path,
    name: &str,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> std::io::Result<()> {
    let mut buf = vec![0u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(io_err)?;
        draw(&root).map_err(io_err)?;
        root.present().map_err(io_err)?;
    }
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, W, H);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(io_err)?;
        w.write_image_data(&buf).map_err(io_err)?;
    }
    crate::output::write_atomic(dir, name, &png_bytes)?;
    Ok(())
}

/// Figure (A): each robot's path (solid), its desired path (dashed), start (circle) and end
/// (filled circle) positions.
pub fn trajectories(dir: &Path, exp: &Experiment, rec: &Record) -> std::io::Result<()> {
    let kk = rec.len();
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut grow = |x: f64, y: f64| {
        lo[0] = lo[0].min(x);
        lo[1] = lo[1].min(y);
        hi[0] = hi[0].max(x);
        hi[1] = hi[1].max(y);
    };
    let desired: Vec<Vec<(f64, f64)>> = (0..rec.n)
        .map(|i| {
            (0..kk)
                .map(|k| {
                    let d = exp.reference.desired(i, rec.time(k));
                    (d.pos[0], d.pos[1])
                })
                .collect()
        })
        .collect();
    for k in 0..kk {
        for r in rec.at(k) {
            if r.pos[0].is_finite() && r.pos[1].is_finite() {
                grow(r.pos[0], r.pos[1]);
            }
        }
    }
    for p in desired.iter().flatten() {
        grow(p.0, p.1);
    }
    // Equal scale on both axes, with a margin.
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * 1.08;
    let cx = (lo[0] + hi[0]) / 2.0;
    let cy = (lo[1] + hi[1]) / 2.0;
    let title = format!("{}: paths ({} controller)", exp.name, exp.controller.name());
    render(dir, "trajectories.png", |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(
                cx - span / 2.0..cx + span / 2.0,
                cy - span / 2.0..cy + span / 2.0,
            )
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, want) in desired.iter().enumerate() {
            let c = colour(i);
            let path: Vec<(f64, f64)> = (0..kk)
                .map(|k| (rec.at(k)[i].pos[0], rec.at(k)[i].pos[1]))
                .collect();
            chart
                .draw_series(DashedLineSeries::new(
                    want.iter().copied(),
                    6,
                    5,
                    c.mix(0.45).stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(path.iter().copied(), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(format!("robot {}", i + 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            let (s, e) = (path[0], path[kk - 1]);
            chart
                .draw_series([
                    Circle::new(s, 5, c.stroke_width(2)),
                    Circle::new(e, 6, c.filled()),
                ])
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}

/// Figure (B): each robot's error norm and their mean over time (mm); topology switches as
/// grey vertical lines, perturbations as red bands.
pub fn error(dir: &Path, exp: &Experiment, rec: &Record) -> std::io::Result<()> {
    let n = rec.n;
    let kk = rec.len();
    let series = mean_error_series(rec);
    let mut ymax = 1e-6f64;
    for k in 0..kk {
        for r in rec.at(k) {
            if r.err_norm.is_finite() {
                ymax = ymax.max(r.err_norm * 1e3);
            }
        }
    }
    let ymax = ymax * 1.05;
    let tmax = exp.duration_s;
    let title = format!("{}: error norm (mean {:.3} mm)", exp.name, {
        let mut s = 0.0;
        for x in &series {
            s += x;
        }
        s / kk as f64 * 1e3
    });
    render(dir, "error.png", |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..tmax, 0.0..ymax)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc("||xi_i - xi_iD|| (mm)")
            .draw()
            .map_err(|e| e.to_string())?;
        for p in &exp.perturbations {
            chart
                .draw_series([Rectangle::new(
                    [(p.start_s, 0.0), (p.end_s, ymax)],
                    RED.mix(0.15).filled(),
                )])
                .map_err(|e| e.to_string())?;
        }
        for s in exp.schedule.segments.iter().skip(1) {
            chart
                .draw_series(LineSeries::new(
                    [(s.start_s, 0.0), (s.start_s, ymax)],
                    BLACK.mix(0.5).stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
        }
        for i in 0..n.min(64) {
            let c = colour(i);
            chart
                .draw_series(LineSeries::new(
                    (0..kk).map(|k| (rec.time(k), rec.at(k)[i].err_norm * 1e3)),
                    c.mix(0.8).stroke_width(1),
                ))
                .map_err(|e| e.to_string())?
                .label(format!("robot {}", i + 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .draw_series(LineSeries::new(
                (0..kk).map(|k| (rec.time(k), series[k] * 1e3)),
                BLACK.stroke_width(3),
            ))
            .map_err(|e| e.to_string())?
            .label("mean (eq. 39)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}
