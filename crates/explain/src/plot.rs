//! Figures: the mean-|phi| heat map (Figs. 5.2 and 5.4) and value-vs-contribution grids (Fig. 5.5),
//! as PNG or SVG chosen by the file extension, written atomically (a temporary file in the same
//! folder, then a rename), so a reader never sees half a figure.
//!
//! Every figure is drawn once, with plotters, as SVG; a PNG is that SVG rasterised by resvg with the
//! embedded DejaVu Sans, so both formats look the same and need no system fonts.

use crate::attributions::{Attributions, DependenceStats, FeatureNames, HeatMap};
use crate::error::{ExplainError, Result};
use crate::matrix::Matrix;
use plotters::coord::Shift;
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontDesc;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// DejaVu Sans (see `assets/DejaVuSans.LICENSE.txt`), embedded so that figures need no system fonts.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(ExplainError::Plot { path: PathBuf::new(), message: "the embedded DejaVu Sans font did not load".into() })
    }
}

/// A font of `px` pixels as rendered. (plotters' SVG backend writes `font-size = size / 1.24`.)
fn font(px: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::Name(FAMILY), px * 1.24, FontStyle::Normal)
}

/// resvg's options with the embedded font as the only (and the sans-serif) family.
fn svg_options() -> &'static resvg::usvg::Options<'static> {
    static OPTIONS: OnceLock<resvg::usvg::Options<'static>> = OnceLock::new();
    OPTIONS.get_or_init(|| {
        let mut opt = resvg::usvg::Options::default();
        let db = opt.fontdb_mut();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
        opt.font_family = "DejaVu Sans".into();
        opt
    })
}

/// Rasterises an SVG document to PNG bytes on a white background.
fn rasterise(svg: &str) -> std::result::Result<Vec<u8>, String> {
    let tree = resvg::usvg::Tree::from_str(svg, svg_options()).map_err(|e| e.to_string())?;
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or("empty figure")?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(&tree, resvg::tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| e.to_string())
}

/// Matplotlib's viridis at nine stops; perceptually uniform and readable in grey print.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// The viridis colour of `t` in `[0, 1]`.
pub fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let lerp = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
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

#[derive(Clone, Copy, PartialEq, Eq)]
enum Format {
    Png,
    Svg,
}

fn format_of(path: &Path) -> Result<Format> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("png") => Ok(Format::Png),
        Some("svg") => Ok(Format::Svg),
        _ => Err(ExplainError::InvalidArgument(format!("{}: figures are written as .png or .svg", path.display()))),
    }
}

/// Something drawable on any plotters backend.
trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String>;
}

fn plot_err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Draws `fig` and writes it to a temporary file next to `path`, then renames it over `path`.
fn write_figure<F: Figure>(fig: &F, path: &Path) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    ensure_font()?;
    let format = format_of(path)?;
    let plot_error = |message: String| ExplainError::Plot { path: path.to_path_buf(), message };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, fig.size()).into_drawing_area();
        fig.draw(&root).map_err(plot_error)?;
        root.present().map_err(|e| plot_error(plot_err(e)))?;
    }
    let bytes = match format {
        Format::Svg => svg.into_bytes(),
        Format::Png => rasterise(&svg).map_err(plot_error)?,
    };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|source| ExplainError::Io { path: dir.to_path_buf(), source })?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("figure");
    let tmp = dir.join(format!(".{name}.{}.{}.tmp", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| ExplainError::Io { path: p, source }
    };
    let result =
        std::fs::write(&tmp, &bytes).map_err(io(&tmp)).and_then(|()| std::fs::rename(&tmp, path).map_err(io(path)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Width in pixels of `text` rendered at `size` pixels.
fn text_width(text: &str, size: f64) -> u32 {
    // Measured with the embedded font, registered first: a figure laid out before any was drawn
    // must get the size it gets later in the process.
    let _ = ensure_font();
    FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Normal).box_size(text).map_or(
        // Fallback estimate if the font cannot measure: 0.6 em per character.
        (text.chars().count() as f64 * size * 0.6) as u32,
        |(w, _)| w,
    )
}

/// "Nice" tick values (1, 2, 2.5 or 5 times a power of ten) from 0 to at least `max`.
fn nice_ticks(max: f64) -> Vec<f64> {
    if max <= 0.0 || !max.is_finite() {
        return vec![0.0];
    }
    let raw = max / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let n = (max / step).floor() as usize;
    (0..=n).map(|k| k as f64 * step).collect()
}

/// The ticks plotters draws on an axis from `lo` to `hi` with at most `labels` labels (the same
/// computation as `configure_mesh().x_labels(labels)`), so that their labels can be measured and
/// formatted before the chart is drawn.
fn axis_ticks(lo: f64, hi: f64, labels: usize) -> Vec<f64> {
    RangedCoordf64::from(lo..hi).key_points(labels)
}

/// How the tick labels of one axis are written: plain decimals with as many digits as the step
/// between two ticks needs (0.6, not `6.00e-1`), the same number on every tick; scientific notation
/// (`2.5e-4`, a mantissa without trailing zeros) only where the axis's largest tick is tiny (below
/// 1e-3) or huge (1e5 or more); zero as "0".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TickFormat {
    /// Digits after the point (of the mantissa, if scientific).
    decimals: usize,
    scientific: bool,
}

/// The fewest decimals (at most 9) that write `step` exactly, up to rounding noise: 0.25 needs
/// two, 0.30000000000000004 one, 5 none.
fn decimals_of(step: f64) -> usize {
    (0..9)
        .find(|&d| {
            let scaled = step * 10f64.powi(d);
            (scaled.round() - scaled).abs() < 1e-6 * scaled.abs().max(1.0)
        })
        .unwrap_or(9) as usize
}

impl TickFormat {
    fn for_ticks(ticks: &[f64]) -> Self {
        let finite: Vec<f64> = ticks.iter().copied().filter(|t| t.is_finite()).collect();
        let magnitude = finite.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        let mut sorted = finite.clone();
        sorted.sort_by(f64::total_cmp);
        let step = sorted.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).fold(f64::INFINITY, f64::min);
        // One tick (or all alike): as many digits as the value itself needs, three at most.
        let step = if step.is_finite() { step } else { magnitude };
        if step == 0.0 {
            return Self { decimals: 0, scientific: false };
        }
        let scientific = !(1e-3..1e5).contains(&magnitude);
        if scientific {
            let unit = 10f64.powf(magnitude.log10().floor());
            Self { decimals: decimals_of(step / unit).min(3), scientific }
        } else {
            Self { decimals: decimals_of(step).min(6), scientific }
        }
    }

    fn format(&self, v: f64) -> String {
        let d = self.decimals;
        let s = if self.scientific {
            // Each label has its own exponent, so the mantissa keeps only the digits it needs.
            let s = format!("{v:.d$e}");
            match s.split_once('e') {
                Some((m, e)) if m.contains('.') => format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.')),
                _ => s,
            }
        } else {
            format!("{v:.d$}")
        };
        // Zero (and a tick that rounds to it, such as -0.000) reads "0".
        if v == 0.0 || s.trim_start_matches('-').chars().all(|c| matches!(c, '0' | '.')) { "0".into() } else { s }
    }
}

/// The tick mark's length in pixels on every chart axis; plotters sets the labels off the axis by
/// twice that.
const TICK_MARK: i32 = 5;
/// Line height of rendered text, as a multiple of its pixel size.
const LINE_HEIGHT: f64 = 1.25;

/// Width in pixels of the label area left of a chart: the labels' gap from the axis, the widest
/// label, a gap, and the (rotated) axis title, so that the title never overlaps the labels.
fn y_label_area(labels: &[String], label_px: f64, title_px: f64) -> u32 {
    let widest = labels.iter().map(|l| text_width(l, label_px)).max().unwrap_or(0) as f64;
    (f64::from(2 * TICK_MARK) + widest + 10.0 + title_px * LINE_HEIGHT + 4.0).ceil() as u32
}

/// Height in pixels of the label area below a chart: the labels' gap, one line of labels, a gap,
/// and the axis title.
fn x_label_area(label_px: f64, title_px: f64) -> u32 {
    (f64::from(2 * TICK_MARK) + label_px * LINE_HEIGHT + 8.0 + title_px * LINE_HEIGHT + 4.0).ceil() as u32
}

/// Pixel size of a chart's tick labels and of its axis titles.
const LABEL_FONT: f64 = 13.0;
const DESC_FONT: f64 = 15.0;

/// The ticks of a chart's two axes, how their labels are written, and the room they need.
struct Axes {
    labels: usize,
    x_format: TickFormat,
    y_format: TickFormat,
    y_labels: Vec<String>,
}

impl Axes {
    fn new(x: (f64, f64), y: (f64, f64), labels: usize) -> Self {
        let x_format = TickFormat::for_ticks(&axis_ticks(x.0, x.1, labels));
        let y_ticks = axis_ticks(y.0, y.1, labels);
        let y_format = TickFormat::for_ticks(&y_ticks);
        let y_labels = y_ticks.iter().map(|t| y_format.format(*t)).collect();
        Self { labels, x_format, y_format, y_labels }
    }

    fn x_area(&self) -> u32 {
        x_label_area(LABEL_FONT, DESC_FONT)
    }

    fn y_area(&self) -> u32 {
        y_label_area(&self.y_labels, LABEL_FONT, DESC_FONT)
    }
}

struct HeatMapFigure<'a> {
    map: &'a HeatMap,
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

const PAD: i32 = 18;
const AXIS_FONT: f64 = 19.0;
const TITLE_FONT: f64 = 24.0;
const BAR_W: i32 = 22;

impl<'a> HeatMapFigure<'a> {
    fn new(map: &'a HeatMap, style: &'a HeatMapStyle) -> Self {
        let cell = style.cell_size.clamp(8, 200) as i32;
        let label_font = (f64::from(cell) * 0.62).clamp(11.0, 18.0);
        let names = map.names();
        let ylab = names.inputs().iter().map(|n| text_width(n, label_font)).max().unwrap_or(0) as i32;
        let xlab = names.outputs().iter().map(|n| text_width(n, label_font)).max().unwrap_or(0) as i32;
        let ticks = nice_ticks(map.max());
        let tick_format = TickFormat::for_ticks(&ticks);
        let tick_w = ticks.iter().map(|t| text_width(&tick_format.format(*t), label_font)).max().unwrap_or(0) as i32;
        let title_h = if style.title.is_empty() { 0 } else { TITLE_FONT as i32 + 16 };
        let grid_w = cell * map.outputs() as i32;
        let grid_h = cell * map.inputs() as i32;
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
        let (rows, cols) = (map.inputs() as i32, map.outputs() as i32);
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
        for (i, n) in map.names().inputs().iter().enumerate() {
            let y = l.top + i as i32 * l.cell + l.cell / 2;
            root.draw_text(n, &ystyle, (l.left - 6, y)).map_err(plot_err)?;
        }
        let xstyle = font(l.label_font)
            .transform(FontTransform::Rotate270)
            .color(&BLACK)
            .pos(Pos::new(HPos::Right, VPos::Center));
        let mut xlab_h = 0;
        for (j, n) in map.names().outputs().iter().enumerate() {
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

/// Writes `map` as a heat map (PNG or SVG by the extension of `path`): inputs down, outputs
/// across, viridis from 0 to the map's own maximum, with a colour bar. A crop made with
/// [`HeatMap::crop_inputs`] therefore gets its own colour scale, as Fig. 5.2 does.
pub fn write_heat_map(map: &HeatMap, path: impl AsRef<Path>, style: &HeatMapStyle) -> Result<()> {
    if map.inputs() == 0 || map.outputs() == 0 {
        return Err(ExplainError::Empty("the heat map"));
    }
    write_figure(&HeatMapFigure::new(map, style), path.as_ref())
}

struct Panel {
    title: String,
    x_name: String,
    y_name: String,
    points: Vec<(f64, f64)>,
    stats: DependenceStats,
}

struct GridFigure<'a> {
    panels: Vec<Panel>,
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
            area.draw_text(&panel.title, &font(17.0).color(&BLACK).pos(centre), (w as i32 / 2, 6)).map_err(plot_err)?;
            let s = panel.stats;
            let stats = format!("Pearson r = {:.3},  Spearman \u{3c1} = {:.3}", s.pearson, s.spearman);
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
                .x_desc(panel.x_name.as_str())
                .y_desc(panel.y_name.as_str())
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

/// Writes value-vs-contribution plots (Fig. 5.5) for the chosen `(input, output)` pairs as a grid,
/// each panel annotated with Pearson's r and Spearman's rho, and returns those statistics.
/// `values` are the explained rows (the attributions' rows, in order).
pub fn write_dependence_grid(
    attributions: &Attributions,
    values: &Matrix,
    pairs: &[(usize, usize)],
    names: &FeatureNames,
    path: impl AsRef<Path>,
    style: &DependenceStyle,
) -> Result<Vec<DependenceStats>> {
    if pairs.is_empty() {
        return Err(ExplainError::Empty("the list of dependence pairs"));
    }
    names.check(attributions.inputs(), attributions.outputs())?;
    let mut panels = Vec::with_capacity(pairs.len());
    for &(i, j) in pairs {
        let stats = attributions.dependence(values, i, j)?;
        let x = values.column(i);
        let y = attributions.contributions(i, j)?;
        let (xi, yj) = (&names.inputs()[i], &names.outputs()[j]);
        panels.push(Panel {
            title: format!("{xi} \u{2192} {yj}"),
            x_name: format!("value of {xi}"),
            y_name: format!("contribution to {yj}"),
            points: x.into_iter().zip(y).collect(),
            stats,
        });
    }
    let fig = GridFigure { panels, style };
    write_figure(&fig, path.as_ref())?;
    Ok(fig.panels.iter().map(|p| p.stats).collect())
}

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
        return Err(ExplainError::Empty("the panels or series of a line plot"));
    }
    if panels
        .iter()
        .flat_map(|p| &p.series)
        .flat_map(|s| &s.points)
        .any(|p| !(p.0.is_finite() && p.1.is_finite() && p.2.is_finite()))
    {
        return Err(ExplainError::InvalidArgument("a line-plot point is not finite".into()));
    }
    write_figure(&LineFigure { panels, panel_size }, path.as_ref())
}

/// One edge of a [`RelationGraph`]: input `from` (left) acts on output `to` (right).
#[derive(Debug, Clone, PartialEq)]
pub struct RelationEdge {
    /// Index into [`RelationGraph::left`].
    pub from: usize,
    /// Index into [`RelationGraph::right`].
    pub to: usize,
    /// Strength in `[0, 1]` (e.g. a share of a map's largest cell; clamped): the line's width.
    pub strength: f64,
    /// Index into [`RelationGraph::kinds`]: the line's colour and legend entry.
    pub kind: usize,
}

/// A bipartite graph of relations: inputs on the left, outputs on the right, one line per edge.
#[derive(Debug, Clone, PartialEq)]
pub struct RelationGraph {
    /// Input names, top to bottom.
    pub left: Vec<String>,
    /// Output names, top to bottom.
    pub right: Vec<String>,
    /// The edges (drawn weakest first, so strong ones lie on top).
    pub edges: Vec<RelationEdge>,
    /// Edge kinds: legend text and colour as RGB (e.g. "both", "SHAP only").
    pub kinds: Vec<(String, (u8, u8, u8))>,
}

/// Labels and size of a relation graph.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphStyle {
    /// Title above the graph (empty for none).
    pub title: String,
    /// Heading of the left column.
    pub left_label: String,
    /// Heading of the right column.
    pub right_label: String,
    /// Line width of a strength-1 edge, in pixels (a strength-0 edge is 1 pixel wide).
    pub max_width: f64,
    /// Vertical distance between two nodes of the longer column, in pixels.
    pub row_height: u32,
}

impl Default for GraphStyle {
    fn default() -> Self {
        Self {
            title: String::new(),
            left_label: "input".into(),
            right_label: "output".into(),
            max_width: 9.0,
            row_height: 26,
        }
    }
}

struct GraphFigure<'a> {
    graph: &'a RelationGraph,
    style: &'a GraphStyle,
    width: i32,
    height: i32,
    left_x: i32,
    right_x: i32,
    top: i32,
    span: i32,
}

const NODE_FONT: f64 = 16.0;

impl<'a> GraphFigure<'a> {
    fn new(graph: &'a RelationGraph, style: &'a GraphStyle) -> Self {
        let widest = |names: &[String]| names.iter().map(|n| text_width(n, NODE_FONT)).max().unwrap_or(0) as i32;
        let title_h = if style.title.is_empty() { 0 } else { TITLE_FONT as i32 + 16 };
        let top = PAD + title_h + AXIS_FONT as i32 + 14;
        let rows = graph.left.len().max(graph.right.len()).max(2) as i32;
        let span = (rows - 1) * style.row_height.clamp(10, 200) as i32;
        let left_x = PAD + widest(&graph.left) + 12;
        let right_x = left_x + 360;
        let legend_h = graph.kinds.len() as i32 * (NODE_FONT as i32 + 8);
        // With room to spare: the title is centred on the figure.
        let title_w = (text_width(&style.title, TITLE_FONT) as f64 * 1.3) as i32;
        let width = (right_x + 12 + widest(&graph.right) + PAD).max(PAD * 2 + title_w);
        let height = top + span + 24 + legend_h + PAD;
        Self { graph, style, width, height, left_x, right_x, top, span }
    }

    fn y(&self, i: usize, n: usize) -> i32 {
        if n <= 1 { self.top + self.span / 2 } else { self.top + (i as i32 * self.span) / (n as i32 - 1) }
    }
}

impl Figure for GraphFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (self.width as u32, self.height as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        let (g, style) = (self.graph, self.style);
        root.fill(&WHITE).map_err(plot_err)?;
        if !style.title.is_empty() {
            let t = font(TITLE_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw_text(&style.title, &t, (self.width / 2, PAD)).map_err(plot_err)?;
        }
        let heading = font(AXIS_FONT).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Bottom));
        let head_y = self.top - 14;
        root.draw_text(&style.left_label, &heading, (self.left_x, head_y)).map_err(plot_err)?;
        root.draw_text(&style.right_label, &heading, (self.right_x, head_y)).map_err(plot_err)?;
        let mut edges: Vec<&RelationEdge> = g.edges.iter().collect();
        edges.sort_by(|a, b| a.strength.total_cmp(&b.strength));
        for e in edges {
            let colour = g.kinds.get(e.kind).map_or(BLACK, |k| RGBColor(k.1.0, k.1.1, k.1.2));
            let w = 1.0 + style.max_width.max(0.0) * e.strength.clamp(0.0, 1.0);
            let (a, b) = ((self.left_x, self.y(e.from, g.left.len())), (self.right_x, self.y(e.to, g.right.len())));
            root.draw(&PathElement::new(vec![a, b], colour.mix(0.75).stroke_width(w.round() as u32)))
                .map_err(plot_err)?;
        }
        let node = |x: i32, y: i32| Circle::new((x, y), 4, BLACK.filled());
        let lstyle = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
        for (i, n) in g.left.iter().enumerate() {
            let y = self.y(i, g.left.len());
            root.draw(&node(self.left_x, y)).map_err(plot_err)?;
            root.draw_text(n, &lstyle, (self.left_x - 10, y)).map_err(plot_err)?;
        }
        let rstyle = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        for (i, n) in g.right.iter().enumerate() {
            let y = self.y(i, g.right.len());
            root.draw(&node(self.right_x, y)).map_err(plot_err)?;
            root.draw_text(n, &rstyle, (self.right_x + 10, y)).map_err(plot_err)?;
        }
        let key = font(NODE_FONT).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        for (k, (label, (r, gr, b))) in g.kinds.iter().enumerate() {
            let colour = RGBColor(*r, *gr, *b);
            let y = self.top + self.span + 24 + k as i32 * (NODE_FONT as i32 + 8);
            root.draw(&PathElement::new(vec![(PAD, y), (PAD + 40, y)], colour.stroke_width(4))).map_err(plot_err)?;
            root.draw_text(label, &key, (PAD + 50, y)).map_err(plot_err)?;
        }
        Ok(())
    }
}

/// Writes `graph` as a bipartite figure (PNG or SVG by the extension of `path`): inputs on the
/// left, outputs on the right, each edge a line whose width grows with its strength and whose
/// colour is its kind's, with a legend of the kinds. An edge naming a node or kind that does not
/// exist, or a strength that is not finite, is refused.
pub fn write_relation_graph(graph: &RelationGraph, path: impl AsRef<Path>, style: &GraphStyle) -> Result<()> {
    if graph.left.is_empty() || graph.right.is_empty() {
        return Err(ExplainError::Empty("the relation graph"));
    }
    for e in &graph.edges {
        if e.from >= graph.left.len() || e.to >= graph.right.len() || e.kind >= graph.kinds.len() {
            return Err(ExplainError::InvalidArgument(format!(
                "edge {} -> {} (kind {}) is out of range: {} inputs, {} outputs, {} kinds",
                e.from,
                e.to,
                e.kind,
                graph.left.len(),
                graph.right.len(),
                graph.kinds.len()
            )));
        }
        if !e.strength.is_finite() {
            return Err(ExplainError::InvalidArgument(format!(
                "edge {} -> {} has strength {}",
                e.from, e.to, e.strength
            )));
        }
    }
    write_figure(&GraphFigure::new(graph, style), path.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(ticks: &[f64]) -> Vec<String> {
        let f = TickFormat::for_ticks(ticks);
        ticks.iter().map(|t| f.format(*t)).collect()
    }

    #[test]
    fn ticks_are_plain_decimals_with_the_digits_of_their_step() {
        assert_eq!(labels(&[0.0, 0.2, 0.4, 0.6000000000000001, 0.8]), ["0", "0.2", "0.4", "0.6", "0.8"]);
        assert_eq!(labels(&[0.1, 0.15, 0.2, 0.25]), ["0.10", "0.15", "0.20", "0.25"]);
        assert_eq!(labels(&[0.0, 0.0025, 0.005, 0.0075, 0.01]), ["0", "0.0025", "0.0050", "0.0075", "0.0100"]);
        assert_eq!(labels(&[0.0, 50.0, 100.0, 150.0]), ["0", "50", "100", "150"]);
        assert_eq!(labels(&[-0.3, -0.2, -0.1, 0.0, 0.1]), ["-0.3", "-0.2", "-0.1", "0", "0.1"]);
        // Rounding noise around zero reads "0", not "-0.0" or "0.0".
        assert_eq!(labels(&[-1e-17, 0.5, 1.0]), ["0", "0.5", "1.0"]);
        assert_eq!(labels(&[0.6]), ["0.6"]);
        assert_eq!(labels(&[0.0]), ["0"]);
        assert_eq!(labels(&[]), Vec::<String>::new());
    }

    #[test]
    fn ticks_are_scientific_only_for_tiny_or_huge_axes() {
        assert_eq!(labels(&[0.0, 2e-5, 4e-5, 6e-5, 8e-5, 1e-4]), ["0", "2e-5", "4e-5", "6e-5", "8e-5", "1e-4"]);
        assert_eq!(labels(&[0.0, 2.5e-4, 5e-4, 7.5e-4]), ["0", "2.5e-4", "5e-4", "7.5e-4"]);
        assert_eq!(labels(&[0.0, 1e5, 2e5]), ["0", "1e5", "2e5"]);
        // An axis reaching 1e-3 is plain.
        assert_eq!(labels(&[0.0, 5e-4, 1e-3]), ["0", "0.0005", "0.0010"]);
        assert_eq!(labels(&[0.0, 2e4, 4e4, 6e4, 8e4]), ["0", "20000", "40000", "60000", "80000"]);
    }

    #[test]
    fn the_axis_ticks_are_those_plotters_draws_and_format_plainly() {
        let ticks = axis_ticks(0.0, 0.65, 8);
        assert_eq!(ticks.len(), 7, "{ticks:?}");
        assert_eq!(labels(&ticks), ["0", "0.1", "0.2", "0.3", "0.4", "0.5", "0.6"]);
        // The heat map's colour bar.
        assert_eq!(labels(&nice_ticks(0.031)), ["0", "0.01", "0.02", "0.03"]);
        assert_eq!(labels(&nice_ticks(0.014)), ["0", "0.0025", "0.0050", "0.0075", "0.0100", "0.0125"]);
    }

    #[test]
    fn a_label_area_holds_the_widest_label_and_the_title() {
        ensure_font().unwrap();
        let narrow = y_label_area(&["0".into()], LABEL_FONT, DESC_FONT);
        let wide = y_label_area(&["0".into(), "0.0075".into()], LABEL_FONT, DESC_FONT);
        assert!(wide >= narrow + text_width("0.0075", LABEL_FONT) - text_width("0", LABEL_FONT), "{narrow} {wide}");
        // Gap to the axis, the label, the rotated title: each needs its pixels.
        assert!(f64::from(narrow) > f64::from(2 * TICK_MARK) + DESC_FONT * LINE_HEIGHT);
        assert!(f64::from(x_label_area(LABEL_FONT, DESC_FONT)) > (LABEL_FONT + DESC_FONT) * LINE_HEIGHT);
    }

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
