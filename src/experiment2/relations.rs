//! Experiment 2's threshold rule: when a cell of a relation map (SHAP's or the simulator's, of
//! actions on the next state) counts as no relation or a strong one, read per output unit. The
//! reduction and the report both read relations by it.

use anyhow::{Context as _, Result};
use causarm_explain::{FeatureNames, HeatMap};
use causarm_layout::Layout;

/// The threshold rule of every relation verdict, relative to the scale of the map it is read
/// from in the cell's output unit ([`unit_scales`]: the largest cell of the action rows among the
/// outputs of that unit, m, rad or 1): a cell below `NONE_SHARE` of it is no relation, a cell at
/// or above `STRONG_SHARE` of it a strong one. Per unit, because a map mixes units: the magnet's
/// switch moves `mgt` by 1 where a joint action moves its joint by some 0.05 rad, so one scale
/// for all would make the verdicts on metres and radians hang on how many switches the sample
/// happens to hold.
pub(super) const NONE_SHARE: f64 = 0.01;
/// See [`NONE_SHARE`].
pub(super) const STRONG_SHARE: f64 = 0.10;

/// The figure's axis labels: the model's input and output columns.
pub(super) fn names(inputs: &[String], outputs: &[String]) -> FeatureNames {
    FeatureNames::new(inputs.iter().cloned(), outputs.iter().cloned())
}

pub(super) fn index(columns: &[String], name: &str) -> Result<usize> {
    columns.iter().position(|c| c == name).with_context(|| format!("the model has no column `{name}`"))
}

/// The input columns of the actions: those after the state's.
pub(super) fn action_inputs(inputs: &[String], outputs: &[String]) -> std::ops::Range<usize> {
    outputs.len()..inputs.len()
}

/// The unit of each state column (`m`, `rad`, `1`), in the layout's order: the units of the FM's
/// outputs.
pub(super) fn output_units(layout: &Layout) -> Vec<String> {
    layout.state_groups().flat_map(|(g, r)| std::iter::repeat_n(g.unit.clone(), r.len())).collect()
}

/// The scale of each output column of a `[input][output]` map (`units.len()` outputs) for the
/// inputs `rows`: the largest cell of those rows among the outputs of the same unit.
pub(super) fn unit_scales(map: &[f64], rows: std::ops::Range<usize>, units: &[String]) -> Vec<f64> {
    let no = units.len();
    let mut by_unit: std::collections::BTreeMap<&str, f64> = Default::default();
    for i in rows {
        for (o, unit) in units.iter().enumerate() {
            let m = by_unit.entry(unit.as_str()).or_insert(0.0);
            *m = m.max(map[i * no + o]);
        }
    }
    units.iter().map(|u| by_unit.get(u.as_str()).copied().unwrap_or(0.0)).collect()
}

/// A cell's share of its scale (0 where the scale is 0).
pub(super) fn share_of(value: f64, scale: f64) -> f64 {
    if scale > 0.0 { value / scale } else { 0.0 }
}

/// A relation map of the actions read by the threshold rule: shares of its scale per unit.
pub(super) struct Relations<'a> {
    map: &'a HeatMap,
    /// Each output's scale ([`unit_scales`]).
    pub(super) scale: Vec<f64>,
}

impl<'a> Relations<'a> {
    pub(super) fn new(map: &'a HeatMap, units: &[String]) -> Self {
        Relations { map, scale: unit_scales(map.as_slice(), 0..map.inputs(), units) }
    }
    pub(super) fn share_at(&self, i: usize, o: usize) -> f64 {
        share_of(self.map.get(i, o), self.scale[o])
    }
    pub(super) fn share(&self, input: &str, output: &str) -> Result<f64> {
        let (i, o) = (index(self.map.names().inputs(), input)?, index(self.map.names().outputs(), output)?);
        Ok(self.share_at(i, o))
    }
    /// The largest share of a row (input against every output) or of some outputs.
    pub(super) fn row_share(&self, input: &str, outputs: &[&str]) -> Result<f64> {
        outputs.iter().map(|o| self.share(input, o)).try_fold(0.0, |m, s| Ok(f64::max(m, s?)))
    }
    pub(super) fn present(&self) -> Vec<bool> {
        let no = self.map.outputs();
        (0..self.map.inputs() * no).map(|k| self.share_at(k / no, k % no) >= NONE_SHARE).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_output_is_scaled_by_the_largest_cell_of_its_unit_among_the_rows_asked() {
        let units: Vec<String> = ["m", "m", "rad", "1"].map(String::from).to_vec();
        // Two inputs x four outputs; the second input's magnet cell (unit 1) is by far the largest.
        let map = [0.02, 0.01, 0.04, 0.0, 0.005, 0.03, 0.01, 1.0];
        assert_eq!(unit_scales(&map, 0..2, &units), vec![0.03, 0.03, 0.04, 1.0]);
        // Only the first input: its own cells set the scales, a zero scale stays zero.
        assert_eq!(unit_scales(&map, 0..1, &units), vec![0.02, 0.02, 0.04, 0.0]);
        // A metre cell's share ignores the magnet: 0.01 m of 0.03 m.
        assert!((share_of(map[1], 0.03) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(share_of(0.5, 0.0), 0.0);
        let layout = causarm_layout::Layout::experiment_2();
        let units = output_units(&layout);
        assert_eq!(units.len(), layout.state_dim());
        let theta0 = layout.state_columns().iter().position(|c| *c == "theta_0").unwrap();
        assert_eq!(units[theta0], "rad");
    }
}
