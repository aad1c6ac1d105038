//! SVG plots of the experiment reports (`cfm experiment report`), drawn with `plotters`'
//! SVG backend (no bitmap, no system fonts: text is emitted as SVG `<text>` elements).
//!
//! Every function renders into a `String` (the SVG document) so callers decide where it
//! goes; [`write_svg`] writes one to a file.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use thiserror::Error;

/// A plotting or writing failure, naming the plot.
#[derive(Debug, Error)]
#[error("plot {name}: {message}")]
pub struct PlotError {
    /// Plot title or file.
    pub name: String,
    /// What went wrong.
    pub message: String,
}

fn perr<E: std::fmt::Display>(name: &str) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError { name: name.to_string(), message: e.to_string() }
}

/// Line colours, cycled by series index.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

const SIZE: (u32, u32) = (640, 440);

/// The chart every plot draws into: f64 axes on an SVG string.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// One plot: a white `size` canvas with `title`, axes over `x` × `y`, what `draw` adds, then
/// the series legend at `legend`; returns the SVG document.
fn render(
    title: &str,
    size: (u32, u32),
    (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
    legend: SeriesLabelPosition,
    draw: impl FnOnce(&mut Chart<'_, '_>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let e = perr(title);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x, y)
            .map_err(&e)?;
        draw(&mut chart)?;
        chart
            .configure_series_labels()
            .position(legend)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(&e)?;
        root.present().map_err(&e)?;
    }
    Ok(svg)
}

/// Draws `pts` as a line of colour `c` labelled `name` in the legend.
fn line(
    chart: &mut Chart<'_, '_>,
    title: &str,
    name: &str,
    pts: Vec<(f64, f64)>,
    c: RGBColor,
) -> Result<(), PlotError> {
    chart
        .draw_series(LineSeries::new(pts, c.stroke_width(2)))
        .map_err(perr(title))?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    Ok(())
}

/// Princeton curves: for each named series, the cumulative fraction of correspondences
/// (values in [0, 1], equally spaced thresholds from 0 to `t_max`) against the threshold.
pub fn princeton_curves(
    title: &str,
    series: &[(String, Vec<f64>)],
    t_max: f64,
) -> Result<String, PlotError> {
    let axes = (0.0..t_max, 0.0..100.0);
    render(title, SIZE, axes, SeriesLabelPosition::LowerRight, |chart| {
        chart
            .configure_mesh()
            .x_desc("geodesic error / sqrt(area)")
            .y_desc("% correspondences")
            .draw()
            .map_err(perr(title))?;
        for (i, (name, curve)) in series.iter().enumerate() {
            let n = curve.len().max(2) - 1;
            let pts: Vec<(f64, f64)> = curve
                .iter()
                .enumerate()
                .filter(|(_, y)| y.is_finite())
                .map(|(j, y)| (t_max * j as f64 / n as f64, 100.0 * y))
                .collect();
            line(chart, title, name, pts, colour(i))?;
        }
        Ok(())
    })
}

/// A line per named series of `(x, y)` points (e.g. AUC against k), y axis `y_range`.
pub fn lines(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
    y_range: (f64, f64),
) -> Result<String, PlotError> {
    let xs = series.iter().flat_map(|s| s.1.iter().map(|p| p.0)).filter(|x| x.is_finite());
    let (mut x0, mut x1) =
        xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if !(x0 < x1) {
        (x0, x1) = if x0.is_finite() { (x0 - 1.0, x0 + 1.0) } else { (0.0, 1.0) };
    }
    let pad = 0.04 * (x1 - x0);
    let axes = ((x0 - pad)..(x1 + pad), y_range.0..y_range.1);
    render(title, SIZE, axes, SeriesLabelPosition::LowerLeft, |chart| {
        chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(perr(title))?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = colour(i);
            let pts: Vec<(f64, f64)> =
                pts.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
            line(chart, title, name, pts.clone(), c)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(perr(title))?;
        }
        Ok(())
    })
}

/// Grouped bars: one group per entry of `groups`, one bar per named series inside each
/// group (`series[s].1[g]` is the height of series `s` in group `g`, NaN = no bar).
pub fn grouped_bars(
    title: &str,
    y_desc: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
    y_max: f64,
) -> Result<String, PlotError> {
    let ng = groups.len().max(1);
    let ns = series.len().max(1);
    let axes = (0.0..ng as f64, 0.0..y_max);
    render(title, (720, 440), axes, SeriesLabelPosition::UpperRight, |chart| {
        let names: Vec<String> = groups.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(ng * 2 + 1)
            .x_label_formatter(&|x| {
                let g = x.floor() as usize;
                if (x - g as f64 - 0.5).abs() < 1e-6 && g < names.len() {
                    names[g].clone()
                } else {
                    String::new()
                }
            })
            .y_desc(y_desc)
            .draw()
            .map_err(perr(title))?;
        let width = 0.8 / ns as f64;
        for (s, (name, vals)) in series.iter().enumerate() {
            let c = colour(s);
            let bars = vals.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(g, &v)| {
                let x0 = g as f64 + 0.1 + s as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.92, v.min(y_max))], c.filled())
            });
            chart
                .draw_series(bars)
                .map_err(perr(title))?
                .label(name.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        Ok(())
    })
}

/// Writes an SVG document to `path`.
pub fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    std::fs::write(path, svg).map_err(perr(&path.display().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_svg_documents() {
        let c = princeton_curves("t", &[("a".into(), vec![0.0, 0.5, 1.0])], 0.25).unwrap();
        assert!(c.contains("<svg") && c.trim_end().ends_with("</svg>"));
        let l = lines("t", "k", "AUC", &[("a".into(), vec![(1.0, 0.5), (2.0, 0.7)])], (0.0, 1.0))
            .unwrap();
        assert!(l.contains("<polyline") || l.contains("<path"), "{l}");
        let b = grouped_bars(
            "t",
            "cov",
            &["p".into(), "q".into()],
            &[("a".into(), vec![0.3, f64::NAN])],
            1.0,
        )
        .unwrap();
        assert!(b.contains("<rect"));
    }
}
