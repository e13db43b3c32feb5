//! Line panels (Fig. 5.1 and experiment 3's curves): curves with a shaded spread, side by side.

use crate::axes::{Axes, DESC_FONT, LABEL_FONT, TICK_MARK};
use crate::error::{PlotError, Result};
use crate::figure::{Figure, font, plot_err, write_figure};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One curve of a [`LinePanel`]: points `(x, mean, spread)`; the spread (e.g. one standard
/// deviation) is drawn as a shaded band around the mean.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// `(x, mean, spread)` triples, in x order.
    pub points: Vec<(f64, f64, f64)>,
}

/// One panel of [`write_line_panels`].
#[derive(Debug, Clone, PartialEq)]
pub struct LinePanel {
    /// Title above the panel.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series>,
}

/// The range of a line panel's axis over values from `lo` to `hi`: exactly that along x; along y
/// (`from_zero`), from 0 (or a little below the least value, if one is negative) to a little above
/// the greatest. A single value gets room either side, so that it lies inside the chart.
fn line_range(lo: f64, hi: f64, from_zero: bool) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        return (0.0, 1.0);
    }
    let (lo, hi) = if from_zero { (lo.min(0.0), hi.max(0.0)) } else { (lo, hi) };
    let span = hi - lo;
    if from_zero && lo == 0.0 && hi == 0.0 {
        // Nothing but zeros (no success at all): the axis of a share, not a sliver around 0.
        return (0.0, 1.0);
    }
    if span <= f64::EPSILON * hi.abs().max(lo.abs()).max(1.0) {
        let pad = lo.abs().max(1e-3) * 0.1;
        return (lo - pad, hi + pad);
    }
    if from_zero {
        let pad = span * 0.08;
        (if lo < 0.0 { lo - pad } else { 0.0 }, if hi > 0.0 { hi + pad } else { 0.0 })
    } else {
        (lo, hi)
    }
}

struct LineFigure<'a> {
    panels: &'a [LinePanel],
    panel_size: (u32, u32),
}

const PALETTE: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

impl Figure for LineFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (self.panel_size.0 * self.panels.len() as u32, self.panel_size.1)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((1, self.panels.len()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            let pts = panel.series.iter().flat_map(|s| s.points.iter());
            let least = |v: &mut dyn Iterator<Item = f64>| v.fold(f64::INFINITY, f64::min);
            let most = |v: &mut dyn Iterator<Item = f64>| v.fold(f64::NEG_INFINITY, f64::max);
            let (x0, x1) = line_range(least(&mut pts.clone().map(|p| p.0)), most(&mut pts.clone().map(|p| p.0)), false);
            let (y0, y1) =
                line_range(least(&mut pts.clone().map(|p| p.1)), most(&mut pts.clone().map(|p| p.1 + p.2)), true);
            let axes = Axes::new((x0, x1), (y0, y1), 8);
            let mut chart = ChartBuilder::on(area)
                .caption(panel.title.as_str(), font(17.0))
                .margin(12)
                .x_label_area_size(axes.x_area())
                .y_label_area_size(axes.y_area())
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(plot_err)?;
            let (fx, fy) = (axes.x_format, axes.y_format);
            let (fx, fy) = (move |v: &f64| fx.format(*v), move |v: &f64| fy.format(*v));
            chart
                .configure_mesh()
                .x_labels(axes.labels)
                .y_labels(axes.labels)
                .set_all_tick_mark_size(TICK_MARK)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .label_style(font(LABEL_FONT))
                .axis_desc_style(font(DESC_FONT))
                .draw()
                .map_err(plot_err)?;
            for (k, s) in panel.series.iter().enumerate() {
                let colour = PALETTE[k % PALETTE.len()];
                // A band, a line: only where they have an extent on the page. usvg skips a polyline
                // of fewer than two points and tiny-skia cannot stroke one of zero length, and both
                // say so on the log; a series that is a single spot is drawn as its markers.
                let pixels = |ys: &mut dyn Iterator<Item = (f64, f64)>| {
                    let mut v: Vec<(i32, i32)> = ys.map(|p| chart.backend_coord(&p)).collect();
                    v.dedup();
                    v.len()
                };
                let band =
                    s.points.iter().any(|p| p.2 > 0.0) && pixels(&mut s.points.iter().map(|p| (p.0, p.1 + p.2))) >= 2;
                let line = pixels(&mut s.points.iter().map(|p| (p.0, p.1))) >= 2;
                if band {
                    let upper = s.points.iter().map(|p| (p.0, p.1 + p.2));
                    let lower = s.points.iter().rev().map(|p| (p.0, (p.1 - p.2).max(y0)));
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            upper.chain(lower).collect::<Vec<_>>(),
                            colour.mix(0.18),
                        )))
                        .map_err(plot_err)?;
                }
                let markers = s.points.iter().map(|p| Circle::new((p.0, p.1), 3, colour.filled()));
                if line {
                    chart
                        .draw_series(LineSeries::new(s.points.iter().map(|p| (p.0, p.1)), colour.stroke_width(2)))
                        .map_err(plot_err)?
                        .label(s.name.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
                    chart.draw_series(markers).map_err(plot_err)?;
                } else {
                    chart
                        .draw_series(markers)
                        .map_err(plot_err)?
                        .label(s.name.as_str())
                        .legend(move |(x, y)| Circle::new((x + 9, y), 4, colour.filled()));
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .label_font(font(13.0))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(plot_err)?;
        }
        Ok(())
    }
}

/// Writes panels of curves with shaded spread side by side (e.g. the mental-simulation error
/// E(k) with its standard deviation, Fig. 5.1), as PNG or SVG by the extension, atomically.
pub fn write_line_panels(panels: &[LinePanel], path: impl AsRef<Path>, panel_size: (u32, u32)) -> Result<()> {
    if panels.is_empty() || panels.iter().any(|p| p.series.is_empty() || p.series.iter().any(|s| s.points.is_empty())) {
        return Err(PlotError::Empty("the panels or series of a line plot"));
    }
    if panels
        .iter()
        .flat_map(|p| &p.series)
        .flat_map(|s| &s.points)
        .any(|p| !(p.0.is_finite() && p.1.is_finite() && p.2.is_finite()))
    {
        return Err(PlotError::InvalidArgument("a line-plot point is not finite".into()));
    }
    write_figure(&LineFigure { panels, panel_size }, path.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_ranges_hold_every_point() {
        assert_eq!(line_range(1.0, 10.0, false), (1.0, 10.0));
        let (lo, hi) = line_range(0.2, 0.6, true);
        assert_eq!(lo, 0.0);
        assert!(hi > 0.6);
        // Negative values (a side of the table) are not cut off.
        let (lo, hi) = line_range(-0.2, 0.3, true);
        assert!(lo < -0.2 && hi > 0.3);
        // One value, or all alike: inside the chart, not on its edge.
        for from_zero in [false, true] {
            let (lo, hi) = line_range(0.4, 0.4, from_zero);
            assert!(lo < 0.4 && 0.4 < hi, "{from_zero}: {lo}..{hi}");
        }
        assert_eq!(line_range(f64::INFINITY, f64::NEG_INFINITY, true), (0.0, 1.0));
        assert_eq!(line_range(0.0, 0.0, true), (0.0, 1.0));
    }
}
