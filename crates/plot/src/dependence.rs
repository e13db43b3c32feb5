//! Dependence grids (Fig. 5.5): one scatter panel per (input, output) pair, an input's values
//! against its contributions to the output, each annotated with their correlations.

use crate::axes::{Axes, DESC_FONT, LABEL_FONT, TICK_MARK};
use crate::error::{PlotError, Result, check_finite};
use crate::figure::{Figure, TITLE_FONT, font, plot_err, write_figure};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Labels and layout of a dependence-plot grid.
#[derive(Debug, Clone, PartialEq)]
pub struct DependenceStyle {
    /// Title above the grid (empty for none).
    pub title: String,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel in pixels.
    pub panel_size: (u32, u32),
}

impl Default for DependenceStyle {
    fn default() -> Self {
        Self { title: String::new(), columns: 3, panel_size: (420, 330) }
    }
}

/// One panel of [`write_dependence_grid`]: an input's values against its contributions to one
/// output (e.g. SHAP values), with the two correlations the panel is annotated with.
#[derive(Debug, Clone, PartialEq)]
pub struct DependencePanel {
    /// The input's name: the panel reads "input → output", its x axis "value of input".
    pub input: String,
    /// The output's name: the y axis reads "contribution to output".
    pub output: String,
    /// `(value, contribution)` points, one per explained row.
    pub points: Vec<(f64, f64)>,
    /// Pearson's r between the values and the contributions.
    pub pearson: f64,
    /// Spearman's rank correlation between them.
    pub spearman: f64,
}

struct GridFigure<'a> {
    panels: &'a [DependencePanel],
    style: &'a DependenceStyle,
}

fn padded_range(v: impl Iterator<Item = f64> + Clone, include_zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if include_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 { span * 0.06 } else { lo.abs().max(1.0) * 0.1 };
    (lo - pad, hi + pad)
}

impl GridFigure<'_> {
    fn grid(&self) -> (u32, u32) {
        let cols = self.style.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols);
        (rows as u32, cols as u32)
    }
    fn title_h(&self) -> u32 {
        if self.style.title.is_empty() { 0 } else { 44 }
    }
}

impl Figure for GridFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = self.grid();
        let (w, h) = self.style.panel_size;
        (cols * w.max(200), rows * h.max(160) + self.title_h())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(plot_err)?;
        let body = if self.style.title.is_empty() {
            root.clone()
        } else {
            let (w, _) = root.dim_in_pixel();
            let t = font(TITLE_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw_text(&self.style.title, &t, (w as i32 / 2, 12)).map_err(plot_err)?;
            root.split_vertically(self.title_h()).1
        };
        let (rows, cols) = self.grid();
        for (panel, area) in self.panels.iter().zip(body.split_evenly((rows as usize, cols as usize))) {
            // Title and statistics above the plot, where they cannot hide points.
            let (w, _) = area.dim_in_pixel();
            let centre = Pos::new(HPos::Center, VPos::Top);
            let title = format!("{} \u{2192} {}", panel.input, panel.output);
            area.draw_text(&title, &font(17.0).color(&BLACK).pos(centre), (w as i32 / 2, 6)).map_err(plot_err)?;
            let stats = format!("Pearson r = {:.3},  Spearman \u{3c1} = {:.3}", panel.pearson, panel.spearman);
            area.draw_text(&stats, &font(13.0).color(&RGBColor(60, 60, 60)).pos(centre), (w as i32 / 2, 30))
                .map_err(plot_err)?;
            let (x0, x1) = padded_range(panel.points.iter().map(|p| p.0), false);
            let (y0, y1) = padded_range(panel.points.iter().map(|p| p.1), true);
            let axes = Axes::new((x0, x1), (y0, y1), 6);
            let mut chart = ChartBuilder::on(&area)
                .margin(10)
                .margin_top(52)
                .x_label_area_size(axes.x_area())
                .y_label_area_size(axes.y_area())
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(plot_err)?;
            let (fx, fy) = (axes.x_format, axes.y_format);
            let (fx, fy) = (move |v: &f64| fx.format(*v), move |v: &f64| fy.format(*v));
            chart
                .configure_mesh()
                .light_line_style(RGBColor(238, 238, 238))
                .bold_line_style(RGBColor(215, 215, 215))
                .x_labels(axes.labels)
                .y_labels(axes.labels)
                .set_all_tick_mark_size(TICK_MARK)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .x_desc(format!("value of {}", panel.input))
                .y_desc(format!("contribution to {}", panel.output))
                .label_style(font(LABEL_FONT))
                .axis_desc_style(font(DESC_FONT))
                .draw()
                .map_err(plot_err)?;
            chart
                .draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], RGBColor(150, 150, 150).stroke_width(1)))
                .map_err(plot_err)?;
            let dot = RGBColor(31, 119, 180).mix(0.55).filled();
            chart.draw_series(panel.points.iter().map(|&(x, y)| Circle::new((x, y), 3, dot))).map_err(plot_err)?;
        }
        Ok(())
    }
}

/// Writes value-vs-contribution plots (Fig. 5.5) as a grid, each panel annotated with Pearson's r
/// and Spearman's rho, as PNG or SVG by the extension of `path`, atomically. No panels, or a
/// point that is not finite, is refused.
pub fn write_dependence_grid(
    panels: &[DependencePanel],
    path: impl AsRef<Path>,
    style: &DependenceStyle,
) -> Result<()> {
    if panels.is_empty() {
        return Err(PlotError::Empty("the list of dependence pairs"));
    }
    for p in panels {
        check_finite(
            || format!("the points of dependence panel {} -> {}", p.input, p.output),
            p.points.iter().flat_map(|&(x, y)| [x, y]),
        )?;
    }
    write_figure(&GridFigure { panels, style }, path.as_ref())
}
