//! Reports: every figure of a run as a row beside the thesis's, written as `metrics.json` and
//! `report.md` (atomically, like every other output of a run).

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;

/// The thesis's own figures (a copy of the project's reference file).
pub const THESIS_RESULTS: &str = include_str!("../docs/thesis-results.toml");

/// A value of the thesis's reference file, by dotted key (`experiment_1.fm_mae_effector_m`).
pub fn thesis_value(key: &str) -> Option<f64> {
    let table: toml::Table = THESIS_RESULTS.parse().expect("the bundled thesis results parse");
    let mut parts = key.split('.');
    let mut v = table.get(parts.next()?)?;
    for p in parts {
        v = v.get(p)?;
    }
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// One reported figure.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Machine-readable key in `metrics.json` (documented in `docs/metrics.md`).
    pub key: String,
    /// What it is, for the report table.
    pub label: String,
    /// Our value.
    pub ours: f64,
    /// Our spread (standard deviation over folds), when there is one.
    pub spread: Option<f64>,
    /// The thesis's value, when it reports one.
    pub thesis: Option<f64>,
    /// Unit.
    pub unit: String,
    /// Whether lower is better (for the "meets the bar" column).
    pub lower_is_better: bool,
    /// A baseline set beside the thesis's own for scale, not a bar to beat: no verdict.
    pub baseline: bool,
}

impl Row {
    /// A row compared with the thesis's `thesis_key`.
    pub fn new(key: &str, label: &str, ours: f64, spread: Option<f64>, thesis_key: Option<&str>, unit: &str) -> Self {
        Row {
            key: key.into(),
            label: label.into(),
            ours,
            spread,
            thesis: thesis_key.and_then(thesis_value),
            unit: unit.into(),
            lower_is_better: true,
            baseline: false,
        }
    }

    /// Marks the row as a baseline: shown beside the thesis's figure, with no verdict.
    pub fn baseline(self) -> Self {
        Row { baseline: true, ..self }
    }

    fn verdict(&self) -> &'static str {
        match self.thesis {
            Some(_) if self.baseline => "n/a (a baseline)",
            Some(t) if (self.ours <= t) == self.lower_is_better => "yes",
            Some(_) => "no",
            None => "—",
        }
    }
}

/// Writes `text` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

fn fmt(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 0.01 && v.abs() < 1e4 {
        format!("{v:.4}")
    } else {
        format!("{v:.3e}")
    }
}

/// The markdown table of `rows`.
pub fn table(rows: &[Row]) -> String {
    let mut s =
        String::from("| figure | ours | thesis | unit | at or better than the thesis |\n|---|---|---|---|---|\n");
    for r in rows {
        let ours = match r.spread {
            Some(sd) => format!("{} ± {}", fmt(r.ours), fmt(sd)),
            None => fmt(r.ours),
        };
        let thesis = r.thesis.map(fmt).unwrap_or_else(|| "—".into());
        s.push_str(&format!("| {} | {ours} | {thesis} | {} | {} |\n", r.label, r.unit, r.verdict()));
    }
    s
}

/// `metrics.json`: every row by key, with value, spread, thesis value and unit.
pub fn metrics_json(rows: &[Row], extra: serde_json::Value) -> String {
    let mut map = serde_json::Map::new();
    for r in rows {
        map.insert(
            r.key.clone(),
            serde_json::json!({
                "value": r.ours, "std": r.spread, "thesis": r.thesis, "unit": r.unit, "baseline": r.baseline,
            }),
        );
    }
    let mut root = serde_json::Map::new();
    root.insert("metrics".into(), serde_json::Value::Object(map));
    root.insert("run".into(), extra);
    serde_json::to_string_pretty(&serde_json::Value::Object(root)).expect("serialises")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_values_are_found_and_compared() {
        assert_eq!(thesis_value("experiment_1.fm_mae_effector_m"), Some(0.002));
        assert_eq!(thesis_value("experiment_1.steps"), Some(500_000.0));
        assert_eq!(thesis_value("experiment_9.nothing"), None);
        let better = Row::new("k", "FM effector", 0.001, None, Some("experiment_1.fm_mae_effector_m"), "m");
        let worse = Row::new("k", "FM effector", 0.003, Some(1e-4), Some("experiment_1.fm_mae_effector_m"), "m");
        let t = table(&[better, worse]);
        assert!(t.contains("| yes |") && t.contains("| no |"), "{t}");
        let baseline =
            Row::new("b", "theta = 0", 0.2, None, Some("experiment_1.im_theta_zero_mae_rad"), "rad").baseline();
        let t = table(std::slice::from_ref(&baseline));
        assert!(t.contains("n/a (a baseline)") && !t.contains("| yes |"), "{t}");
        let json: serde_json::Value = serde_json::from_str(&metrics_json(&[baseline], serde_json::json!({}))).unwrap();
        assert_eq!(json["metrics"]["b"]["baseline"], true);
    }
}
