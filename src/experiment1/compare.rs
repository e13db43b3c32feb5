//! Two variants of experiment 1's data side by side: the joint steps each babbling produces (a
//! histogram and its figures), the table of both variants' rows, and which is closer to the
//! thesis's Table 5.2.

use super::DataVariant;
use crate::report::{Row, format_value};
use anyhow::{Context, Result};
use causarm_datagen::{MotorBabbling, TargetDistribution};
use causarm_dataset::Transitions;
use causarm_plot::{LinePanel, Series, write_line_panels};
use std::path::Path;

/// The arm's joints: the first seven action columns (the Panda's eighth is the gripper, held).
const ARM: usize = 7;

/// Bins of the action-step histogram.
const BINS: usize = 50;

/// What one variant's report found, to be set beside another's.
#[derive(Debug, Clone)]
pub(super) struct Outcome {
    /// What the data are, in a few words (the column's heading).
    pub(super) description: String,
    /// Every row of its report (models, floor, baselines, joint steps, mental simulation).
    pub(super) rows: Vec<Row>,
    /// Its joint steps.
    pub(super) steps: ActionSteps,
}

/// A second data variant's outcome, for the run's report.
#[derive(Debug, Clone)]
pub(super) struct Beside {
    /// The variant's config.
    pub(super) variant: DataVariant,
    /// What its stages found.
    pub(super) outcome: Outcome,
}

/// The joint steps |a_j(t)| of the arm's seven joints in one variant's data.
#[derive(Debug, Clone)]
pub(super) struct ActionSteps {
    /// |a_j(t)| of every transition and arm joint (rad).
    abs_rad: Vec<f64>,
    /// The most a capped servo moves a joint in one step (cap x step duration), if servos cap it.
    cap_rad: Option<f64>,
}

impl ActionSteps {
    /// The arm's joint steps in `data`, made by `routine`.
    pub(super) fn new(data: &Transitions, routine: &MotorBabbling) -> Self {
        let abs_rad =
            (0..data.len()).flat_map(|r| data.actions.row(r)[..ARM].iter().map(|a| f64::from(a.abs()))).collect();
        let cap_rad = routine.scene.servo.as_ref().map(|s| s.max_velocity_rad_s * routine.scene.step_duration_s());
        ActionSteps { abs_rad, cap_rad }
    }

    /// Rows `actions.mean_abs_rad`, `actions.sd_abs_rad` and, with a cap, `actions.at_cap_share`
    /// (the share of joint steps within 1% of the cap).
    pub(super) fn rows(&self) -> Vec<Row> {
        let (mean, sd) = causarm_layout::stats::mean_std(&self.abs_rad);
        let mut rows = vec![
            Row::new("actions.mean_abs_rad", "mean joint step size abs(a_j(t)), arm joints", mean)
                .spread(sd)
                .unit("rad"),
        ];
        if let Some(cap) = self.cap_rad {
            let at = self.abs_rad.iter().filter(|&&a| (a - cap).abs() <= 0.01 * cap).count() as f64
                / self.abs_rad.len().max(1) as f64;
            rows.push(Row::new(
                "actions.at_cap_share",
                &format!("share of joint steps within 1% of the cap ({} rad)", format_value(cap)),
                at,
            ));
        }
        rows
    }

    /// The histogram of |a_j(t)| over `[0, top_rad]`: (bin centre, share of all joint steps);
    /// steps beyond `top_rad` are left out.
    fn histogram(&self, top_rad: f64) -> Vec<(f64, f64, f64)> {
        let width = top_rad / BINS as f64;
        let mut counts = [0usize; BINS];
        for &a in self.abs_rad.iter().filter(|&&a| a <= top_rad) {
            counts[((a / width) as usize).min(BINS - 1)] += 1;
        }
        let n = self.abs_rad.len().max(1) as f64;
        counts.iter().enumerate().map(|(i, &c)| ((i as f64 + 0.5) * width, c as f64 / n, 0.0)).collect()
    }

    /// The 99.9th percentile of |a_j(t)|: the histogram's range, so that the rare large steps (a
    /// joint kicked by a contact) do not squeeze the rest into a few bins.
    fn top(&self) -> f64 {
        let mut sorted = self.abs_rad.clone();
        sorted.sort_by(f64::total_cmp);
        sorted.get((sorted.len() as f64 * 0.999) as usize).or(sorted.last()).copied().unwrap_or(0.0)
    }
}

/// What a babbling routine's data are, in a few words.
pub(super) fn describe(routine: &MotorBabbling) -> String {
    let targets = match routine.distribution {
        TargetDistribution::Normal => "normal targets (Table 5.1)",
        TargetDistribution::Uniform => "uniform targets",
    };
    match &routine.scene.servo {
        Some(s) => format!("{targets}, servos capped at {} rad/s", s.max_velocity_rad_s),
        None => format!("{targets}, position servos"),
    }
}

/// Writes `action_steps.{png,svg}` into `figures`: one panel per variant (own y scale; the same
/// x range, up to the largest 99.9th percentile), the share of arm-joint steps per bin of
/// |a_j(t)|.
pub(super) fn write_step_histograms(figures: &Path, variants: &[(&str, &ActionSteps)]) -> Result<()> {
    let top = variants.iter().map(|(_, s)| s.top()).fold(0.0, f64::max).max(1e-6);
    let panels: Vec<LinePanel> = variants
        .iter()
        .map(|(name, steps)| LinePanel {
            title: (*name).into(),
            x_label: "|a_j(t)| of the 7 arm joints [rad]".into(),
            y_label: format!("share of joint steps per {} rad", format_value(top / BINS as f64)),
            series: vec![Series { name: "joint steps".into(), points: steps.histogram(top) }],
        })
        .collect();
    for ext in ["png", "svg"] {
        write_line_panels(&panels, figures.join(format!("action_steps.{ext}")), (560, 400))?;
    }
    Ok(())
}

/// The markdown table of two variants' rows, matched by key (a row either lacks shows "—").
pub(super) fn side_by_side(first: &Outcome, second: &Outcome) -> String {
    let mut s =
        format!("| figure | {} | {} | thesis | unit |\n|---|---|---|---|---|\n", first.description, second.description);
    let cell = |r: Option<&Row>| match r {
        Some(Row { ours, spread: Some(sd), .. }) => format!("{} ± {}", format_value(*ours), format_value(*sd)),
        Some(r) => format_value(r.ours),
        None => "—".into(),
    };
    let mut keys: Vec<&Row> = first.rows.iter().collect();
    keys.extend(second.rows.iter().filter(|r| !first.rows.iter().any(|f| f.key == r.key)));
    for row in keys {
        let find = |o: &Outcome| o.rows.iter().find(|r| r.key == row.key).cloned();
        let (a, b) = (find(first), find(second));
        let thesis = row.thesis.map(format_value).unwrap_or_else(|| "—".into());
        s.push_str(&format!(
            "| {} | {} | {} | {thesis} | {} |\n",
            row.label,
            cell(a.as_ref()),
            cell(b.as_ref()),
            row.unit
        ));
    }
    s
}

/// The IM rows of Table 5.2 that have a thesis figure and are not baselines.
const TABLE_5_2_KEYS: [&str; 4] =
    ["im.monolithic_adamw.mae_rad", "im.pre_network.mae_rad", "im.assembly.mae_rad", "im.base_true_theta.mae_rad"];

/// How far an outcome's Table 5.2 rows are from the thesis's: the mean of |log10(ours / thesis)|
/// over [`TABLE_5_2_KEYS`] (0: the same figures; 1: a factor of ten off on average). An outcome
/// that lacks one of those rows, or its thesis figure, is an error naming it.
pub(super) fn distance_to_table_5_2(outcome: &Outcome) -> Result<f64> {
    let mut sum = 0.0;
    for key in TABLE_5_2_KEYS {
        let row = outcome.rows.iter().find(|r| r.key == key);
        let (ours, thesis) = row
            .and_then(|r| Some((r.ours, r.thesis?)))
            .with_context(|| format!("{} has no `{key}` row beside the thesis", outcome.description))?;
        sum += (ours / thesis).log10().abs();
    }
    Ok(sum / TABLE_5_2_KEYS.len() as f64)
}

/// A row's value by key.
pub(super) fn value(outcome: &Outcome, key: &str) -> Option<f64> {
    outcome.rows.iter().find(|r| r.key == key).map(|r| r.ours)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(description: &str, rows: Vec<Row>) -> Outcome {
        Outcome { description: description.into(), rows, steps: ActionSteps { abs_rad: vec![], cap_rad: None } }
    }

    fn thesis_row(key: &str, thesis_key: &str, factor: f64) -> Row {
        let t = crate::thesis::Thesis::of(&format!("experiment_1.{thesis_key}"));
        Row::new(key, key, t * factor).unit("rad").thesis(&format!("experiment_1.{thesis_key}"))
    }

    #[test]
    fn the_distance_to_table_5_2_is_the_mean_log_ratio_either_way() {
        let keys = [
            ("im.monolithic_adamw.mae_rad", "im_monolithic_adamw_mae_rad"),
            ("im.pre_network.mae_rad", "im_prenet_mae_rad"),
            ("im.assembly.mae_rad", "im_assembly_mae_rad"),
            ("im.base_true_theta.mae_rad", "im_monolithic_adam_mae_rad"),
        ];
        let at = |factor: f64| outcome("x", keys.iter().map(|(k, t)| thesis_row(k, t, factor)).collect());
        assert!(distance_to_table_5_2(&at(1.0)).unwrap() < 1e-12);
        assert!((distance_to_table_5_2(&at(10.0)).unwrap() - 1.0).abs() < 1e-12);
        assert!((distance_to_table_5_2(&at(0.1)).unwrap() - 1.0).abs() < 1e-12);
        // An outcome without the rows is not "at distance 0": it is refused.
        let err = distance_to_table_5_2(&outcome("empty", vec![])).unwrap_err();
        assert!(err.to_string().contains("im.monolithic_adamw.mae_rad"), "{err}");
    }

    #[test]
    fn the_side_by_side_table_matches_rows_by_key_and_marks_a_missing_one() {
        let a = outcome("first", vec![Row::new("k1", "one", 1.0).spread(0.5).unit("rad")]);
        let b = outcome("second", vec![Row::new("k2", "two", 2.0), Row::new("k1", "one", 3.0).unit("rad")]);
        let t = side_by_side(&a, &b);
        assert!(t.starts_with("| figure | first | second | thesis | unit |"), "{t}");
        assert!(t.contains("| one | 1.0000 ± 0.5000 | 3.0000 | — | rad |"), "{t}");
        assert!(t.contains("| two | — | 2.0000 | — | 1 |"), "{t}");
    }

    #[test]
    fn the_step_histogram_counts_shares_and_the_cap_share_counts_steps_at_the_cap() {
        let steps = ActionSteps { abs_rad: vec![0.01, 0.0833, 0.0833, 0.0833, 0.5], cap_rad: Some(0.0833) };
        let top = 0.1;
        let h = steps.histogram(top);
        assert_eq!(h.len(), BINS);
        // The step beyond the range is left out: four of five shown.
        assert!((h.iter().map(|p| p.1).sum::<f64>() - 0.8).abs() < 1e-12);
        let rows = steps.rows();
        let share = rows.iter().find(|r| r.key == "actions.at_cap_share").unwrap().ours;
        assert!((share - 0.6).abs() < 1e-12);
        assert_eq!(steps.top(), 0.5);
    }
}
