//! Chart axes: where the ticks go, how their labels are written, and the room the labels and the
//! axis titles need beside a chart.

use crate::figure::text_width;
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;

/// "Nice" tick values (1, 2, 2.5 or 5 times a power of ten) from 0 to at least `max`.
pub(crate) fn nice_ticks(max: f64) -> Vec<f64> {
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
pub(crate) struct TickFormat {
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
    pub(crate) fn for_ticks(ticks: &[f64]) -> Self {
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

    pub(crate) fn format(&self, v: f64) -> String {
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
pub(crate) const TICK_MARK: i32 = 5;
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
pub(crate) const LABEL_FONT: f64 = 13.0;
pub(crate) const DESC_FONT: f64 = 15.0;

/// The ticks of a chart's two axes, how their labels are written, and the room they need.
pub(crate) struct Axes {
    pub(crate) labels: usize,
    pub(crate) x_format: TickFormat,
    pub(crate) y_format: TickFormat,
    y_labels: Vec<String>,
}

impl Axes {
    pub(crate) fn new(x: (f64, f64), y: (f64, f64), labels: usize) -> Self {
        let x_format = TickFormat::for_ticks(&axis_ticks(x.0, x.1, labels));
        let y_ticks = axis_ticks(y.0, y.1, labels);
        let y_format = TickFormat::for_ticks(&y_ticks);
        let y_labels = y_ticks.iter().map(|t| y_format.format(*t)).collect();
        Self { labels, x_format, y_format, y_labels }
    }

    pub(crate) fn x_area(&self) -> u32 {
        x_label_area(LABEL_FONT, DESC_FONT)
    }

    pub(crate) fn y_area(&self) -> u32 {
        y_label_area(&self.y_labels, LABEL_FONT, DESC_FONT)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figure::ensure_font;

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
}
