//! Plots of the bench harness: each chart is written as SVG and as PNG.

use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use std::path::Path;

/// One named series of points.
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
}

fn palette(k: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[k % C.len()]
}

fn bounds(series: &[Series], log: bool, pick: impl Fn(&(f64, f64)) -> f64) -> (f64, f64) {
    let vals: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(&pick))
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .collect();
    let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    if log {
        (lo / 1.5, hi * 1.5)
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-12);
        (lo - pad, hi + pad)
    }
}

/// A log-log scatter plot with lines joining each series' points in order, written to
/// `stem.svg` and `stem.png`.
pub fn loglog(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    let (x0, x1) = bounds(series, true, |p| p.0);
    let (y0, y1) = bounds(series, true, |p| p.1);
    macro_rules! draw {
        ($backend:expr) => {{
            let root = $backend.into_drawing_area();
            root.fill(&WHITE)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
            chart
                .configure_mesh()
                .x_desc(xlabel)
                .y_desc(ylabel)
                .x_label_formatter(&|v| format!("{v:.0e}"))
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .draw()?;
            for (k, s) in series.iter().enumerate() {
                let c = palette(k);
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .cloned()
                    .filter(|p| p.0 > 0.0 && p.1 > 0.0 && p.0.is_finite() && p.1.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts.clone(), c.stroke_width(1)))?
                    .label(s.name.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
                chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
            root.present()?;
        }};
    }
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    draw!(SVGBackend::new(&svg, (900, 600)));
    draw!(BitMapBackend::new(&png, (900, 600)));
    Ok(())
}

/// A heat map of categories: `cells[row][col]` an index into `legend`, drawn with
/// `colors`; rows are labelled by `row_labels` (bottom to top), columns by
/// `col_labels`.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    col_labels: &[String],
    row_labels: &[String],
    cells: &[Vec<usize>],
    legend: &[(&str, RGBColor)],
) -> anyhow::Result<()> {
    let (nc, nr) = (col_labels.len(), row_labels.len());
    // Room for the longest row label (about 7 px a character at this size).
    let label_px = row_labels.iter().map(|l| l.len()).max().unwrap_or(0) as u32 * 7 + 20;
    let label_px = label_px.max(80);
    macro_rules! draw {
        ($backend:expr) => {{
            let root = $backend.into_drawing_area();
            root.fill(&WHITE)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(title, ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(45)
                .y_label_area_size(label_px)
                .build_cartesian_2d(
                    (0..nc.max(1) - 1).into_segmented(),
                    (0..nr.max(1) - 1).into_segmented(),
                )?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(xlabel)
                .y_desc(ylabel)
                .x_labels(nc + 1)
                .y_labels(nr + 1)
                .x_label_formatter(&|c| match c {
                    SegmentValue::CenterOf(c) => col_labels.get(*c).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .y_label_formatter(&|r| match r {
                    SegmentValue::CenterOf(r) => row_labels.get(*r).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .draw()?;
            for (r, row) in cells.iter().enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    let col = legend.get(v).map(|l| l.1).unwrap_or(BLACK);
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [
                            (SegmentValue::Exact(c), SegmentValue::Exact(r)),
                            (SegmentValue::Exact(c + 1), SegmentValue::Exact(r + 1)),
                        ],
                        col.filled(),
                    )))?;
                }
            }
            for (name, col) in legend.iter() {
                let col = *col;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [
                            (SegmentValue::Exact(0), SegmentValue::Exact(0)),
                            (SegmentValue::Exact(0), SegmentValue::Exact(0)),
                        ],
                        col.filled(),
                    )))?
                    .label(*name)
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 10, y + 5)], col.filled())
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerRight)
                .draw()?;
            root.present()?;
        }};
    }
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    let size = (110 * nc as u32 + 180 + label_px, 60 * nr as u32 + 200);
    draw!(SVGBackend::new(&svg, size));
    draw!(BitMapBackend::new(&png, size));
    Ok(())
}

/// Lines on linear axes (time series), written to `stem.svg` and `stem.png`.
pub fn lines(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    let (x0, x1) = bounds(series, false, |p| p.0);
    let (y0, y1) = bounds(series, false, |p| p.1);
    macro_rules! draw {
        ($backend:expr) => {{
            let root = $backend.into_drawing_area();
            root.fill(&WHITE)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc(xlabel)
                .y_desc(ylabel)
                .draw()?;
            for (k, s) in series.iter().enumerate() {
                let c = palette(k);
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .cloned()
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(1)))?
                    .label(s.name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
            root.present()?;
        }};
    }
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    draw!(SVGBackend::new(&svg, (900, 600)));
    draw!(BitMapBackend::new(&png, (900, 600)));
    Ok(())
}
