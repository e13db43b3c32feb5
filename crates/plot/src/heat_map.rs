//! Heat maps (Figs. 5.2 and 5.4): a labelled matrix of non-negative values in viridis, with a
//! colour bar from 0 to the map's largest value.

use crate::axes::{TickFormat, nice_ticks};
use crate::error::{PlotError, Result, check_finite};
use crate::figure::{AXIS_FONT, Figure, PAD, TITLE_FONT, font, plot_err, text_width, viridis, write_figure};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// The cells of a heat map: `rows x columns` finite values, row-major (row `i` is drawn `i`-th
/// from the top, column `j` `j`-th from the left), with the names of both axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatMapData<'a> {
    values: &'a [f64],
    rows: &'a [String],
    columns: &'a [String],
}

impl<'a> HeatMapData<'a> {
    /// Cells from row-major `values` and the names of the rows and columns; the lengths must
    /// agree and every value must be finite.
    pub fn new(values: &'a [f64], rows: &'a [String], columns: &'a [String]) -> Result<Self> {
        let (r, c) = (rows.len(), columns.len());
        if values.len() != r * c {
            return Err(PlotError::LengthMismatch {
                what: format!("heat map values ({r} x {c})"),
                expected: r * c,
                got: values.len(),
            });
        }
        check_finite(|| "heat map values".into(), values.iter().copied())?;
        Ok(Self { values, rows, columns })
    }

    /// Names of the rows, top to bottom.
    pub fn rows(&self) -> &'a [String] {
        self.rows
    }

    /// Names of the columns, left to right.
    pub fn columns(&self) -> &'a [String] {
        self.columns
    }

    /// The value of one cell.
    pub fn get(&self, row: usize, column: usize) -> f64 {
        assert!(row < self.rows.len() && column < self.columns.len(), "index out of range");
        self.values[row * self.columns.len() + column]
    }

    /// The largest value (0 for a map of negative values only), the top of the colour bar.
    pub fn max(&self) -> f64 {
        self.values.iter().copied().fold(0.0, f64::max)
    }
}

/// Labels of a heat map figure.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatMapStyle {
    /// Title above the map (empty for none).
    pub title: String,
    /// Title of the vertical axis (the inputs).
    pub input_axis: String,
    /// Title of the horizontal axis (the outputs).
    pub output_axis: String,
    /// Label of the colour bar.
    pub colour_bar_label: String,
    /// Side of one cell in pixels.
    pub cell_size: u32,
}

impl Default for HeatMapStyle {
    fn default() -> Self {
        Self {
            title: String::new(),
            input_axis: "input feature (t)".into(),
            output_axis: "output feature (t + 1)".into(),
            colour_bar_label: "mean |SHAP value|".into(),
            cell_size: 26,
        }
    }
}

struct HeatMapFigure<'a> {
    map: HeatMapData<'a>,
    style: &'a HeatMapStyle,
    layout: HeatLayout,
}

struct HeatLayout {
    width: u32,
    height: u32,
    left: i32,
    top: i32,
    cell: i32,
    label_font: f64,
    bar_x: i32,
    bar_h: i32,
    ticks: Vec<f64>,
    tick_format: TickFormat,
}

const BAR_W: i32 = 22;

impl<'a> HeatMapFigure<'a> {
    fn new(map: HeatMapData<'a>, style: &'a HeatMapStyle) -> Self {
        let cell = style.cell_size.clamp(8, 200) as i32;
        let label_font = (f64::from(cell) * 0.62).clamp(11.0, 18.0);
        let ylab = map.rows().iter().map(|n| text_width(n, label_font)).max().unwrap_or(0) as i32;
        let xlab = map.columns().iter().map(|n| text_width(n, label_font)).max().unwrap_or(0) as i32;
        let ticks = nice_ticks(map.max());
        let tick_format = TickFormat::for_ticks(&ticks);
        let tick_w = ticks.iter().map(|t| text_width(&tick_format.format(*t), label_font)).max().unwrap_or(0) as i32;
        let title_h = if style.title.is_empty() { 0 } else { TITLE_FONT as i32 + 16 };
        let grid_w = cell * map.columns().len() as i32;
        let grid_h = cell * map.rows().len() as i32;
        let left = PAD + AXIS_FONT as i32 + 10 + ylab + 8;
        let top = PAD + title_h;
        let bar_h = grid_h.max(180);
        let bar_x = left + grid_w + 28;
        let width = bar_x + BAR_W + 8 + tick_w + 12 + AXIS_FONT as i32 + PAD;
        let grid_bottom = top + grid_h + 6 + xlab + 14 + AXIS_FONT as i32 + PAD;
        let height = grid_bottom.max(top + bar_h + PAD);
        let width = width.max(left + text_width(&style.title, TITLE_FONT) as i32 + PAD);
        let layout = HeatLayout {
            width: width as u32,
            height: height as u32,
            left,
            top,
            cell,
            label_font,
            bar_x,
            bar_h,
            ticks,
            tick_format,
        };
        Self { map, style, layout }
    }
}

impl Figure for HeatMapFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (self.layout.width, self.layout.height)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        let (map, style, l) = (self.map, self.style, &self.layout);
        root.fill(&WHITE).map_err(plot_err)?;
        let label = font(l.label_font).color(&BLACK);
        let max = map.max();
        let (rows, cols) = (map.rows().len() as i32, map.columns().len() as i32);
        let grid_right = l.left + cols * l.cell;
        let grid_bottom = l.top + rows * l.cell;
        if !style.title.is_empty() {
            let t = font(TITLE_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw_text(&style.title, &t, ((l.left + grid_right) / 2, PAD)).map_err(plot_err)?;
        }
        // Cells: row i (input i) from the top, column j (output j) from the left.
        for i in 0..rows {
            for j in 0..cols {
                let v = map.get(i as usize, j as usize);
                let c = viridis(if max > 0.0 { v / max } else { 0.0 });
                let (x0, y0) = (l.left + j * l.cell, l.top + i * l.cell);
                root.draw(&Rectangle::new([(x0, y0), (x0 + l.cell, y0 + l.cell)], c.filled())).map_err(plot_err)?;
            }
        }
        root.draw(&Rectangle::new([(l.left, l.top), (grid_right, grid_bottom)], BLACK.stroke_width(1)))
            .map_err(plot_err)?;
        // Input names on the left, output names below (reading upwards).
        let ystyle = label.clone().pos(Pos::new(HPos::Right, VPos::Center));
        for (i, n) in map.rows().iter().enumerate() {
            let y = l.top + i as i32 * l.cell + l.cell / 2;
            root.draw_text(n, &ystyle, (l.left - 6, y)).map_err(plot_err)?;
        }
        let xstyle = font(l.label_font)
            .transform(FontTransform::Rotate270)
            .color(&BLACK)
            .pos(Pos::new(HPos::Right, VPos::Center));
        let mut xlab_h = 0;
        for (j, n) in map.columns().iter().enumerate() {
            let x = l.left + j as i32 * l.cell + l.cell / 2;
            root.draw_text(n, &xstyle, (x, grid_bottom + 6)).map_err(plot_err)?;
            xlab_h = xlab_h.max(text_width(n, l.label_font) as i32);
        }
        // Axis titles.
        let axis = font(AXIS_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw_text(&style.output_axis, &axis, ((l.left + grid_right) / 2, grid_bottom + 6 + xlab_h + 14))
            .map_err(plot_err)?;
        let vaxis =
            font(AXIS_FONT).transform(FontTransform::Rotate270).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw_text(&style.input_axis, &vaxis, (PAD, (l.top + grid_bottom) / 2)).map_err(plot_err)?;
        // Colour bar: a gradient from 0 (bottom) to the map's maximum (top), with ticks.
        let (bx, by, bh) = (l.bar_x, l.top, l.bar_h);
        for k in 0..bh {
            let t = 1.0 - f64::from(k) / f64::from((bh - 1).max(1));
            root.draw(&Rectangle::new([(bx, by + k), (bx + BAR_W, by + k + 1)], viridis(t).filled()))
                .map_err(plot_err)?;
        }
        root.draw(&Rectangle::new([(bx, by), (bx + BAR_W, by + bh)], BLACK.stroke_width(1))).map_err(plot_err)?;
        let tick_style = label.clone().pos(Pos::new(HPos::Left, VPos::Center));
        let mut tick_w = 0;
        for &t in &l.ticks {
            let y = by + bh - 1 - if max > 0.0 { ((t / max) * f64::from(bh - 1)).round() as i32 } else { 0 };
            root.draw(&PathElement::new(vec![(bx + BAR_W, y), (bx + BAR_W + 5, y)], BLACK.stroke_width(1)))
                .map_err(plot_err)?;
            let s = l.tick_format.format(t);
            tick_w = tick_w.max(text_width(&s, l.label_font) as i32);
            root.draw_text(&s, &tick_style, (bx + BAR_W + 8, y)).map_err(plot_err)?;
        }
        let bar_axis =
            font(AXIS_FONT).transform(FontTransform::Rotate270).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw_text(&style.colour_bar_label, &bar_axis, (bx + BAR_W + 8 + tick_w + 12, by + bh / 2))
            .map_err(plot_err)?;
        Ok(())
    }
}

/// Writes `map` as a heat map (PNG or SVG by the extension of `path`): rows (the inputs) down,
/// columns (the outputs) across, viridis from 0 to the map's own maximum, with a colour bar. A
/// crop of a larger map therefore gets its own colour scale, as Fig. 5.2 does.
pub fn write_heat_map(map: &HeatMapData<'_>, path: impl AsRef<Path>, style: &HeatMapStyle) -> Result<()> {
    if map.rows().is_empty() || map.columns().is_empty() {
        return Err(PlotError::Empty("the heat map"));
    }
    write_figure(&HeatMapFigure::new(*map, style), path.as_ref())
}
