//! The paper's figures (A) and (B) of each experiment: paths, and error norm over time.

use crate::traces::{Traces, MAX_ERROR_LINES};
use formation::experiment::Experiment;
use formation::sim::sample_time;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

const W: u32 = 1000;
const H: u32 = 800;

/// The most robots a legend names one by one; beyond that one entry stands for them all
/// (a thousand names would cover the figure).
const MAX_LEGEND_ROBOTS: usize = 12;

/// The legend's name for robot i's line, `drawn` of the `n` robots drawn: each robot by its
/// number up to [`MAX_LEGEND_ROBOTS`], else one name, on the first, for all of them.
fn legend_name(i: usize, drawn: usize, n: usize) -> Option<String> {
    if drawn <= MAX_LEGEND_ROBOTS {
        Some(format!("robot {}", i + 1))
    } else if i > 0 {
        None
    } else if drawn < n {
        Some(format!("robots 1-{drawn} of {n}, a colour each"))
    } else {
        Some(format!("robots 1-{n}, a colour each"))
    }
}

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

/// The mark of a sample whose command the safety filter changed (black) or stopped (red):
/// colours no robot has.
const FILTER_ACTIVE: RGBColor = RGBColor(0, 0, 0);
const FILTER_STOPPED: RGBColor = RGBColor(255, 0, 0);

/// A tick label: at most three decimals, trailing zeros dropped, never "-0".
fn tick(v: &f64) -> String {
    let s = format!("{:.3}", v);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" | "" => "0".into(),
        s => s.into(),
    }
}

/// The ranges that show the box [lo, hi] at one scale on both axes in a plotting area of
/// `w` x `h` pixels (metres per pixel equal), centred, with a 4% margin on the tighter axis.
pub fn equal_aspect(lo: [f64; 2], hi: [f64; 2], w: u32, h: u32) -> [(f64, f64); 2] {
    let (w, h) = (w.max(1) as f64, h.max(1) as f64);
    let span = [(hi[0] - lo[0]).max(1e-3), (hi[1] - lo[1]).max(1e-3)];
    let per_px = (span[0] / w).max(span[1] / h) * 1.08;
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    [
        (c[0] - per_px * w / 2.0, c[0] + per_px * w / 2.0),
        (c[1] - per_px * h / 2.0, c[1] + per_px * h / 2.0),
    ]
}

fn io_err<E: std::fmt::Display>(e: E) -> std::io::Error {
    std::io::Error::other(format!("plot: {e}"))
}

/// The labels' font (Debian's `fonts-dejavu-core`, which `scripts/setup.sh` installs), read
/// from its file and rasterised by ab_glyph: looking a font up through fontconfig parses the
/// system's whole font configuration at every start (the cost is in ARCHITECTURE.md).
const FONT_FILE: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers [`FONT_FILE`] as "sans-serif" once per process (the later calls give the first
/// one's result).
fn register_font() -> std::io::Result<()> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let done = DONE.get_or_init(|| {
        let bytes = std::fs::read(FONT_FILE).map_err(|e| {
            format!("the figures' font {FONT_FILE}: {e} (apt-get install fonts-dejavu-core)")
        })?;
        // the font table keeps the bytes for the process's life
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes.leak())
            .map_err(|_| format!("the figures' font {FONT_FILE}: not a TrueType font"))
    });
    done.clone().map_err(std::io::Error::other)
}

/// Draws into an RGB buffer and writes it as PNG through `write_atomic`.
fn render(
    dir: &Path,
    name: &str,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> std::io::Result<()> {
    register_font()?;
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
        // fdeflate's fast mode: a figure of flat colours compresses about as well, in a
        // fraction of the time of the default (which was most of a small run's command)
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(io_err)?;
        w.write_image_data(&buf).map_err(io_err)?;
    }
    crate::files::write_atomic(dir, name, &png_bytes)?;
    Ok(())
}

/// The chart of a figure: metres on both axes.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Each robot's desired path, sample by sample.
fn desired_paths(exp: &Experiment, tr: &Traces) -> Vec<Vec<(f64, f64)>> {
    (0..tr.robots())
        .map(|i| {
            (0..tr.len())
                .map(|k| {
                    let d = exp.reference.desired(i, sample_time(k, exp.rate_hz));
                    (d.pos[0], d.pos[1])
                })
                .collect()
        })
        .collect()
}

/// The box around every finite position recorded and every desired one.
fn bounds(tr: &Traces, desired: &[Vec<(f64, f64)>]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let recorded = tr.positions().iter().copied();
    for (x, y) in recorded.chain(desired.iter().flatten().copied()) {
        if x.is_finite() && y.is_finite() {
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
    }
    (lo, hi)
}

/// The safety filter's marks in the legend.
fn legend_filter(chart: &mut Chart) -> Result<(), String> {
    let none = || std::iter::empty::<Circle<(f64, f64), i32>>();
    for (label, c) in [
        ("safety filter active (x)", FILTER_ACTIVE),
        ("stopped by the filter (x)", FILTER_STOPPED),
    ] {
        chart
            .draw_series(none())
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(move |(x, y)| Cross::new((x + 10, y), 4, c.stroke_width(1)));
    }
    Ok(())
}

/// A cross on the paths at every sample whose command in force the safety filter changed
/// or stopped.
fn filter_marks(chart: &mut Chart, tr: &Traces) -> Result<(), String> {
    use formation::safety::Outcome;
    let marks = tr.marks.iter().map(|m| {
        let c = match m.outcome {
            Outcome::Infeasible => FILTER_STOPPED,
            _ => FILTER_ACTIVE,
        };
        Cross::new(m.at, 3, c.stroke_width(1))
    });
    chart.draw_series(marks).map_err(|e| e.to_string())?;
    Ok(())
}

/// What the marks mean, in the legend (the robots' colours follow).
fn legend_marks(chart: &mut Chart) -> Result<(), String> {
    let grey = BLACK.mix(0.6);
    let none = || std::iter::empty::<Circle<(f64, f64), i32>>();
    chart
        .draw_series(none())
        .map_err(|e| e.to_string())?
        .label("desired path (dashed)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], grey.stroke_width(1)));
    chart
        .draw_series(none())
        .map_err(|e| e.to_string())?
        .label("start (open circle)")
        .legend(move |(x, y)| Circle::new((x + 10, y), 5, grey.stroke_width(2)));
    chart
        .draw_series(none())
        .map_err(|e| e.to_string())?
        .label("end (filled circle)")
        .legend(move |(x, y)| Circle::new((x + 10, y), 6, grey.filled()));
    Ok(())
}

/// Robot i's path (solid), its desired path (dashed), its start and end.
fn robot_path(chart: &mut Chart, i: usize, want: &[(f64, f64)], tr: &Traces) -> Result<(), String> {
    let c = colour(i);
    let path: Vec<(f64, f64)> = tr.path(i).collect();
    let dashed = DashedLineSeries::new(want.iter().copied(), 6, 5, c.mix(0.45).stroke_width(1));
    chart.draw_series(dashed).map_err(|e| e.to_string())?;
    // many robots' paths fill the floor whatever their width: 1 px, drawn as lines, not
    // as the polygons of a wider stroke
    let width = if tr.robots() > MAX_LEGEND_ROBOTS {
        1
    } else {
        2
    };
    let line = chart
        .draw_series(LineSeries::new(path.iter().copied(), c.stroke_width(width)))
        .map_err(|e| e.to_string())?;
    if let Some(name) = legend_name(i, tr.robots(), tr.robots()) {
        line.label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    let (s, e) = (path[0], path[path.len() - 1]);
    chart
        .draw_series([
            Circle::new(s, 5, c.stroke_width(2)),
            Circle::new(e, 6, c.filled()),
        ])
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Figure (A): each robot's path (solid), its desired path (dashed), start (circle) and end
/// (filled circle) positions; crosses where the safety filter acted.
pub fn trajectories(dir: &Path, exp: &Experiment, tr: &Traces) -> std::io::Result<()> {
    let desired = desired_paths(exp, tr);
    let (lo, hi) = bounds(tr, &desired);
    let title = format!("{}: paths ({} controller)", exp.name, exp.controller.name());
    render(dir, "trajectories.png", |root| {
        let builder = || {
            let mut b = ChartBuilder::on(root);
            b.caption(&title, ("sans-serif", 26))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(60);
            b
        };
        // Equal scale on both axes: the ranges follow the plotting area's pixels.
        let (w, h) = builder()
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)
            .map_err(|e| e.to_string())?
            .plotting_area()
            .dim_in_pixel();
        let [xr, yr] = equal_aspect(lo, hi, w, h);
        let mut chart = builder()
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(|e| e.to_string())?;
        legend_marks(&mut chart)?;
        if exp.safety.is_some() {
            legend_filter(&mut chart)?;
        }
        for (i, want) in desired.iter().enumerate() {
            robot_path(&mut chart, i, want, tr)?;
        }
        filter_marks(&mut chart, tr)?;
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

/// Figure (B): each robot's error norm and their mean over time (mm), on a linear scale
/// (the convergence) above a logarithmic one (the steady state, which is invisible next to
/// the start on the linear one); topology switches as grey vertical lines, perturbations as
/// red bands. `series`: the mean error norm of every sample.
pub fn error(dir: &Path, exp: &Experiment, tr: &Traces, series: &[f64]) -> std::io::Result<()> {
    let kk = series.len();
    let mut ymax = 1e-6f64;
    let mut ymin = f64::INFINITY;
    let drawn = (0..tr.robots().min(MAX_ERROR_LINES)).flat_map(|i| tr.error(i));
    for e in drawn.chain(series.iter().copied()) {
        if e.is_finite() {
            ymax = ymax.max(e * 1e3);
            if e > 0.0 {
                ymin = ymin.min(e * 1e3);
            }
        }
    }
    let ymax = ymax * 1.05;
    // (the log panel's floor: the smallest error, but not below a nanometre)
    let ymin = if ymin.is_finite() {
        (ymin * 0.8).max(1e-6)
    } else {
        ymax / 1e3
    };
    let mean = series.iter().sum::<f64>() / kk as f64 * 1e3;
    let title = format!("{}: error norm (mean {mean:.3} mm)", exp.name);
    render(dir, "error.png", |root| {
        let (top, bottom) = root.split_vertically(H / 2);
        let panel = Panel {
            exp,
            tr,
            series,
            tmax: exp.duration_s,
        };
        panel.draw(&top, Some(&title), 0.0..ymax, false)?;
        panel.draw(&bottom, None, ymin..ymax, true)
    })
}

/// One panel of figure (B).
struct Panel<'a> {
    exp: &'a Experiment,
    tr: &'a Traces,
    series: &'a [f64],
    tmax: f64,
}

impl Panel<'_> {
    fn draw(
        &self,
        area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
        title: Option<&str>,
        y: std::ops::Range<f64>,
        log: bool,
    ) -> Result<(), String> {
        let mut b = ChartBuilder::on(area);
        if let Some(t) = title {
            b.caption(t, ("sans-serif", 26));
        }
        b.margin(15).x_label_area_size(40).y_label_area_size(70);
        if log {
            let chart = b
                .build_cartesian_2d(0.0..self.tmax, y.log_scale())
                .map_err(|e| e.to_string())?;
            self.fill(chart, "||e_i|| (mm, log scale)")
        } else {
            let chart = b
                .build_cartesian_2d(0.0..self.tmax, y)
                .map_err(|e| e.to_string())?;
            self.fill(chart, "||xi_i - xi_iD|| (mm)")
        }
    }

    fn fill<'b, Y>(
        &self,
        mut chart: ChartContext<'b, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
        y_desc: &str,
    ) -> Result<(), String>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let exp = self.exp;
        let (lo, hi) = {
            let r = chart.y_range();
            (r.start, r.end)
        };
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(y_desc)
            .x_label_formatter(&tick)
            .draw()
            .map_err(|e| e.to_string())?;
        for (k, p) in exp.perturbations.iter().enumerate() {
            let s = chart
                .draw_series([Rectangle::new(
                    [(p.start_s, lo), (p.end_s, hi)],
                    RED.mix(0.15).filled(),
                )])
                .map_err(|e| e.to_string())?;
            if k == 0 {
                s.label("perturbation (robot held still)").legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], RED.mix(0.3).filled())
                });
            }
        }
        for (k, s) in exp.schedule.segments.iter().skip(1).enumerate() {
            let d = chart
                .draw_series(LineSeries::new(
                    [(s.start_s, lo), (s.start_s, hi)],
                    BLACK.mix(0.5).stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                d.label("topology switch").legend(|(x, y)| {
                    PathElement::new(vec![(x + 10, y - 6), (x + 10, y + 6)], BLACK.mix(0.5))
                });
            }
        }
        self.lines(&mut chart, lo)?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())
    }

    /// Each drawn robot's error norm and their mean, in mm, never below `floor`.
    fn lines<'b, Y>(
        &self,
        chart: &mut ChartContext<'b, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
        floor: f64,
    ) -> Result<(), String>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (exp, tr) = (self.exp, self.tr);
        let t = |k: usize| sample_time(k, exp.rate_hz);
        let drawn = tr.robots().min(MAX_ERROR_LINES);
        for i in 0..drawn {
            let c = colour(i);
            let line = chart
                .draw_series(LineSeries::new(
                    tr.error(i)
                        .enumerate()
                        .map(|(k, e)| (t(k), (e * 1e3).max(floor))),
                    c.mix(0.8).stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            if let Some(name) = legend_name(i, drawn, tr.robots()) {
                line.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
        }
        chart
            .draw_series(LineSeries::new(
                self.series
                    .iter()
                    .enumerate()
                    .map(|(k, e)| (t(k), (e * 1e3).max(floor))),
                BLACK.stroke_width(3),
            ))
            .map_err(|e| e.to_string())?
            .label("mean (eq. 39)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the rule by hand: 4 robots are named one by one; 1,000 get one name, on the
    /// first line; the error figure's 64 lines of 1,000 robots say so.
    #[test]
    fn a_legend_names_a_few_robots_and_summarises_many() {
        let names = |drawn, n| -> Vec<(usize, String)> {
            (0..drawn)
                .filter_map(|i| legend_name(i, drawn, n).map(|s| (i, s)))
                .collect()
        };
        let four = names(4, 4);
        assert_eq!(four.len(), 4);
        assert_eq!(four[3], (3, "robot 4".to_string()));
        assert_eq!(names(12, 12).len(), 12);
        assert_eq!(
            names(1000, 1000),
            [(0, "robots 1-1000, a colour each".to_string())]
        );
        assert_eq!(
            names(64, 1000),
            [(0, "robots 1-64 of 1000, a colour each".to_string())]
        );
    }

    /// Truth: equal metres per pixel on both axes, the box inside, centred.
    #[test]
    fn the_paths_are_drawn_at_one_scale() {
        let [x, y] = equal_aspect([-1.0, -0.5], [1.0, 0.5], 870, 690);
        let (sx, sy) = ((x.1 - x.0) / 870.0, (y.1 - y.0) / 690.0);
        assert!((sx - sy).abs() < 1e-12 * sx, "{sx} vs {sy} m/px");
        assert!(x.0 < -1.0 && x.1 > 1.0 && y.0 < -0.5 && y.1 > 0.5);
        assert!((x.0 + x.1).abs() < 1e-12 && (y.0 + y.1).abs() < 1e-12);
    }

    /// Robot 1 driven along a straight line from `from` to `to` over 30 samples.
    fn straight(from: (f64, f64), to: (f64, f64)) -> (Experiment, formation::sim::Record) {
        use formation::sim::Record;
        let mut f = formation::experiment::preset("set1").unwrap();
        f.set_agents(1);
        let exp = f.validate().unwrap();
        let k = 30;
        let samples = (0..k)
            .map(|j| {
                let s = j as f64 / (k - 1) as f64;
                let mut r = formation::sim::RobotSample::zero();
                r.pos[0] = from.0 + s * (to.0 - from.0);
                r.pos[1] = from.1 + s * (to.1 - from.1);
                r
            })
            .collect();
        let rec = Record {
            n: 1,
            dims: 2,
            rate_hz: 30.0,
            samples,
        };
        (exp, rec)
    }

    /// The pixels of robot 1's colour in trajectories.png: (column, row).
    fn robot_pixels(dir: &Path) -> Vec<(usize, usize)> {
        pixels_of(dir, colour(0))
    }

    /// Truth: the data drawn. A path straight up is a vertical line of robot 1's colour whose
    /// filled end circle is at its top (y up on the page), a path to the right a horizontal
    /// one (x to the right): the longest run of the colour is along the path, hundreds of
    /// pixels, and the widest row of the vertical one (the end's filled circle, 13 px) lies in
    /// its upper half. A figure with its axes swapped or flipped, or without the path, fails.
    #[test]
    fn a_path_is_drawn_where_it_goes() {
        let count = |v: &[(usize, usize)], by_row: bool| {
            let mut m = std::collections::BTreeMap::new();
            for &(x, y) in v {
                *m.entry(if by_row { y } else { x }).or_insert(0usize) += 1;
            }
            m
        };
        for (to, vertical) in [((0.0, 1.0), true), ((1.0, 0.0), false)] {
            let dir = tempfile::tempdir().unwrap();
            let (exp, rec) = straight((0.0, 0.0), to);
            trajectories(dir.path(), &exp, &Traces::of(&rec)).unwrap();
            let px = robot_pixels(dir.path());
            let (along, across) = (count(&px, !vertical), count(&px, vertical));
            let longest = along.values().copied().max().unwrap_or(0);
            assert!(longest > 200, "the path is {longest} px long");
            let widest_across = across.values().copied().max().unwrap_or(0);
            assert!(
                longest > 5 * widest_across,
                "{longest} vs {widest_across} px"
            );
            if vertical {
                // the column of the path, and the rows where the circles widen it
                let col = *along.iter().max_by_key(|(_, n)| **n).unwrap().0;
                let near: Vec<(usize, usize)> = px
                    .iter()
                    .copied()
                    .filter(|p| p.0.abs_diff(col) <= 8)
                    .collect();
                let rows = count(&near, true);
                let (lo, hi) = (*rows.keys().next().unwrap(), *rows.keys().last().unwrap());
                let end = *rows.iter().max_by_key(|(_, n)| **n).unwrap().0;
                assert!(
                    end < (lo + hi) / 2,
                    "the end circle at row {end} of {lo}..{hi}"
                );
            }
        }
    }

    /// The pixels of colour `c` in trajectories.png: (column, row).
    fn pixels_of(dir: &Path, c: RGBColor) -> Vec<(usize, usize)> {
        let file = std::fs::File::open(dir.join("trajectories.png")).unwrap();
        let mut reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let w = info.width as usize;
        let px = buf[..info.buffer_size()].chunks(3).enumerate();
        px.filter(|(_, p)| *p == [c.0, c.1, c.2])
            .map(|(k, _)| (k % w, k / w))
            .collect()
    }

    /// Truth: the samples marked. A path straight up whose first third the filter changed and
    /// whose last sample it stopped: red crosses only at the top (the end), black ones only
    /// in the lower third, on the path's column; without marks in the record, no red at all.
    #[test]
    fn the_filters_marks_are_where_it_acted() {
        use formation::safety::Outcome;
        let dir = tempfile::tempdir().unwrap();
        let (exp, mut rec) = straight((0.0, 0.0), (0.0, 1.0));
        trajectories(dir.path(), &exp, &Traces::of(&rec)).unwrap();
        assert!(pixels_of(dir.path(), FILTER_STOPPED).is_empty());
        for k in 0..10 {
            rec.samples[k].safety = Outcome::Active.code() as f64;
        }
        rec.samples[29].safety = Outcome::Infeasible.code() as f64;
        trajectories(dir.path(), &exp, &Traces::of(&rec)).unwrap();
        let px = robot_pixels(dir.path());
        let mut per_col = std::collections::BTreeMap::new();
        for p in &px {
            *per_col.entry(p.0).or_insert(0usize) += 1;
        }
        let col = *per_col.iter().max_by_key(|(_, n)| **n).unwrap().0;
        let path: Vec<_> = px.iter().filter(|p| p.0 == col).collect();
        let (top, bottom) = (
            path.iter().map(|p| p.1).min().unwrap(),
            path.iter().map(|p| p.1).max().unwrap(),
        );
        let red = pixels_of(dir.path(), FILTER_STOPPED);
        assert!(!red.is_empty());
        assert!(
            red.iter()
                .all(|p| p.1 <= top + 12 && p.0.abs_diff(col) <= 8),
            "{red:?} top {top} col {col}"
        );
        let third = bottom - (bottom - top) / 3;
        let black_on_path: Vec<_> = pixels_of(dir.path(), FILTER_ACTIVE)
            .into_iter()
            .filter(|p| p.0.abs_diff(col) <= 4 && p.1 > top + 8 && p.1 < bottom + 8)
            .collect();
        assert!(!black_on_path.is_empty());
        assert!(
            black_on_path.iter().all(|p| p.1 >= third - 8),
            "{black_on_path:?}"
        );
    }

    #[test]
    fn ticks_never_say_minus_zero() {
        assert_eq!(tick(&-0.0), "0");
        assert_eq!(tick(&-0.0001), "0");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&-1.5), "-1.5");
        assert_eq!(tick(&2.0), "2");
    }
}
