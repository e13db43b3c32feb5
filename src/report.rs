//! Reports: every figure of a run as a row beside the thesis's, written as `metrics.json` and
//! `report.md` (atomically, like every other output of a run).

use anyhow::{Context, Result};
use causarm_dataset::Transitions;
use causarm_layout::Layout;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::{CvReport, FmConfig, ImConfig, TrainConfig};
use serde::Serialize;

use crate::thesis::Thesis;

/// One reported figure: our value beside the thesis's, built as
/// `Row::new(key, label, value).spread(sd).unit("m").thesis("experiment_1.fm_mae_effector_m")`.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// Unit (`1` for a plain number).
    pub unit: String,
    /// Whether lower is better (for the "meets the bar" column).
    pub lower_is_better: bool,
    /// A baseline set beside the thesis's own for scale, not a bar to beat: no verdict.
    pub baseline: bool,
}

impl Row {
    /// A figure without a unit, spread or thesis figure, where lower is better.
    pub fn new(key: &str, label: &str, ours: f64) -> Self {
        Row {
            key: key.into(),
            label: label.into(),
            ours,
            spread: None,
            thesis: None,
            unit: "1".into(),
            lower_is_better: true,
            baseline: false,
        }
    }

    /// The row with its spread over folds.
    pub fn spread(self, sd: f64) -> Self {
        Row { spread: Some(sd), ..self }
    }

    /// The row in `unit` (`m`, `rad`, `share`, `s`).
    pub fn unit(self, unit: &str) -> Self {
        Row { unit: unit.into(), ..self }
    }

    /// The row beside the thesis's figure under `key` in its reference file
    /// ([`Thesis::of`]: a key the file lacks is a bug, and panics naming it).
    pub fn thesis(self, key: &str) -> Self {
        Row { thesis: Some(Thesis::of(key)), ..self }
    }

    /// [`Row::thesis`] when `key` is given.
    pub fn thesis_opt(self, key: Option<&str>) -> Self {
        match key {
            Some(key) => self.thesis(key),
            None => self,
        }
    }

    /// The row where higher is better (success rates, agreements).
    pub fn higher_is_better(self) -> Self {
        Row { lower_is_better: false, ..self }
    }

    /// Marks the row as a baseline: shown beside the thesis's figure, with no verdict.
    pub fn baseline(self) -> Self {
        Row { baseline: true, ..self }
    }

    /// Whether we meet the thesis's figure: "yes", "no", or "level" where the two lie within our
    /// spread of each other (a difference the folds do not resolve).
    fn verdict(&self) -> &'static str {
        match self.thesis {
            Some(_) if self.baseline => "n/a (a baseline)",
            Some(t) if self.spread.is_some_and(|sd| (self.ours - t).abs() <= sd) => "level",
            Some(t) if (self.ours <= t) == self.lower_is_better => "yes",
            Some(_) => "no",
            None => "—",
        }
    }
}

/// A figure as the report tables write it: 4 decimals between 0.01 and 10,000, else 4 significant
/// digits in scientific notation.
pub fn format_value(v: f64) -> String {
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
            Some(sd) => format!("{} ± {}", format_value(r.ours), format_value(sd)),
            None => format_value(r.ours),
        };
        let thesis = r.thesis.map(format_value).unwrap_or_else(|| "—".into());
        s.push_str(&format!("| {} | {ours} | {thesis} | {} | {} |\n", r.label, r.unit, r.verdict()));
    }
    s
}

/// One line of the summary a run prints when it ends: a few of its report's figures under a title
/// (`FM test MAE: effector position 0.0021 ± 0.0001 m (thesis 0.0020), ...`).
#[derive(Debug, Clone, PartialEq)]
pub struct Headline {
    /// What the figures are (`FM test MAE, 5 folds`).
    pub title: String,
    /// The figures, each a row of the report under a short label.
    pub figures: Vec<Row>,
}

impl Headline {
    /// A line of `figures` taken from the report's `rows` by key, each as `(key, short label)`; a
    /// key the report does not have is an error (the headline would otherwise quote nothing).
    pub fn pick(title: &str, rows: &[Row], figures: &[(&str, &str)]) -> Result<Self> {
        let figures = figures
            .iter()
            .map(|&(key, label)| {
                let row = rows.iter().find(|r| r.key == key).with_context(|| format!("the report has no `{key}`"))?;
                Ok(Row { label: label.into(), ..row.clone() })
            })
            .collect::<Result<_>>()?;
        Ok(Headline { title: title.into(), figures })
    }
}

/// A figure in a line of text: three significant digits as a plain decimal (0.00210, 0.0123,
/// 12.3), scientific only below 1e-4 or from 1e5; zero as "0".
fn short_value(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { v.to_string() };
    }
    if (1e-4..1e5).contains(&v.abs()) {
        let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.2e}")
    }
}

impl std::fmt::Display for Headline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:", self.title)?;
        for (i, r) in self.figures.iter().enumerate() {
            let sep = if i == 0 { " " } else { ", " };
            if r.unit == "share" {
                write!(f, "{sep}{} {:.0}%", r.label, 100.0 * r.ours)?;
                continue;
            }
            write!(f, "{sep}{} {}", r.label, short_value(r.ours))?;
            if let Some(sd) = r.spread {
                write!(f, " ± {}", short_value(sd))?;
            }
            if !r.unit.is_empty() && r.unit != "1" {
                write!(f, " {}", r.unit)?;
            }
            if let Some(t) = r.thesis {
                write!(f, " (thesis {})", short_value(t))?;
            }
        }
        Ok(())
    }
}

/// A markdown report built from parts: headings, paragraphs, tables of rows or of facts, notes
/// and figures, each added from data rather than written into one long format string.
#[derive(Debug, Clone, Default)]
pub struct Markdown {
    text: String,
}

impl Markdown {
    /// A report with a title.
    pub fn new(title: &str) -> Self {
        Markdown { text: format!("# {title}\n\n") }
    }

    /// A section heading (`##`).
    pub fn section(&mut self, title: &str) -> &mut Self {
        self.text.push_str(&format!("## {title}\n\n"));
        self
    }

    /// A paragraph.
    pub fn paragraph(&mut self, text: &str) -> &mut Self {
        self.text.push_str(text.trim_end());
        self.text.push_str("\n\n");
        self
    }

    /// A two-column table of named facts (what was run, with what settings).
    pub fn facts(&mut self, facts: &[(&str, String)]) -> &mut Self {
        self.text.push_str("| setting | value |\n|---|---|\n");
        for (name, value) in facts {
            self.text.push_str(&format!("| {name} | {value} |\n"));
        }
        self.text.push('\n');
        self
    }

    /// The table of figures beside the thesis's ([`table`]).
    pub fn rows(&mut self, rows: &[Row]) -> &mut Self {
        self.text.push_str(&table(rows));
        self.text.push('\n');
        self
    }

    /// A table of cells under a header (a comparison the rows-beside-the-thesis table cannot
    /// hold, e.g. one column per model variant); a row shorter than the header is padded.
    pub fn grid(&mut self, header: &[&str], rows: &[Vec<String>]) -> &mut Self {
        let line = |cells: &mut dyn Iterator<Item = &str>| format!("| {} |\n", cells.collect::<Vec<_>>().join(" | "));
        self.text.push_str(&line(&mut header.iter().copied()));
        self.text.push_str(&line(&mut header.iter().map(|_| "---")));
        for row in rows {
            let cells = (0..header.len()).map(|i| row.get(i).map_or("", String::as_str));
            self.text.push_str(&line(&mut cells.into_iter()));
        }
        self.text.push('\n');
        self
    }

    /// Numbered notes.
    pub fn notes(&mut self, notes: &[String]) -> &mut Self {
        for (i, n) in notes.iter().enumerate() {
            self.text.push_str(&format!("{}. {}\n", i + 1, n.trim()));
        }
        self.text.push('\n');
        self
    }

    /// An embedded figure, by its path relative to the report.
    pub fn figure(&mut self, alt: &str, path: &str) -> &mut Self {
        self.text.push_str(&format!("![{alt}]({path})\n\n"));
        self
    }

    /// The markdown text.
    pub fn finish(&self) -> String {
        format!("{}\n", self.text.trim_end())
    }
}

/// A finding checked by a measurement: a number, the rule it is judged by, and whether it holds.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// Machine-readable key in `metrics.json`'s `checks` (documented in `docs/metrics.md`).
    pub key: String,
    /// The finding, for the report.
    pub label: String,
    /// The measured number.
    pub value: f64,
    /// The rule (`< 0.01`).
    pub rule: String,
    /// Whether the finding holds by that rule.
    pub holds: bool,
}

impl Markdown {
    /// A table of checked findings.
    pub fn checks(&mut self, checks: &[Check]) -> &mut Self {
        self.text.push_str("| finding | measured | rule | holds |\n|---|---|---|---|\n");
        for c in checks {
            let holds = if c.holds { "yes" } else { "no" };
            self.text.push_str(&format!("| {} | {} | {} | {holds} |\n", c.label, format_value(c.value), c.rule));
        }
        self.text.push('\n');
        self
    }
}

/// Named facts of a report's settings table ([`Markdown::facts`]).
pub type Facts = Vec<(&'static str, String)>;

/// The settings facts of an FM trained over folds and a monolithic IM: their shapes, epochs and
/// training times (`fm_s` for all folds and the all-data FM, `im_s` for the IM's folds).
pub fn fm_im_facts(
    (fm, fm_train): (&FmConfig, &TrainConfig),
    (im, im_train): (&ImConfig, &TrainConfig),
    fm_s: f64,
    im_s: f64,
) -> [(&'static str, String); 2] {
    [
        (
            "FM",
            format!(
                "trunk {:?}, heads {:?}, {:?}; {} epochs ({fm_s:.0} s for all folds and the all-data FM)",
                fm.trunk, fm.head, fm.activation, fm_train.epochs
            ),
        ),
        (
            "IM",
            format!(
                "monolithic, hidden {:?}, {} epochs of {:?} ({im_s:.0} s)",
                im.hidden, im_train.epochs, im_train.optimizer.kind
            ),
        ),
    ]
}

/// What every report says first about its run: the facts `run`, `config` (the preset, and whether
/// it was edited) and `seed`, and the same for `metrics.json`'s `run` object (with the experiment,
/// the episodes generated and the CPU threads), for the experiment to extend.
pub fn run_facts(
    run: &crate::RunDir,
    config: &crate::ExperimentConfig,
) -> Result<(Facts, serde_json::Map<String, serde_json::Value>)> {
    let edited = config.is_edited()?;
    let (preset, seed) = (config.preset(), config.seed());
    let facts = vec![
        ("run", format!("`{}`", run.name())),
        ("config", format!("the `{}` preset{}", preset.name(), if edited { ", edited" } else { "" })),
        ("seed", seed.to_string()),
    ];
    let json = serde_json::json!({
        "experiment": config.number(), "run": run.name(), "preset": preset, "preset_edited": edited, "seed": seed,
        "episodes": config.datagen().episodes, "threads": causarm_models::cpu_threads(),
    });
    let serde_json::Value::Object(map) = json else { unreachable!("a JSON object") };
    Ok((facts, map))
}

/// `metrics.json`: every row by key, with value, spread, thesis value and unit.
pub fn metrics_json(rows: &[Row], extra: serde_json::Value) -> String {
    metrics_json_with_checks(rows, &[], extra)
}

/// `metrics.json` with checked findings under `checks` (by key: value, rule, holds); without
/// checks it is [`metrics_json`]'s.
pub fn metrics_json_with_checks(rows: &[Row], checks: &[Check], extra: serde_json::Value) -> String {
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
    if !checks.is_empty() {
        let checks = checks
            .iter()
            .map(|c| (c.key.clone(), serde_json::json!({"value": c.value, "rule": c.rule, "holds": c.holds})))
            .collect();
        root.insert("checks".into(), serde_json::Value::Object(checks));
    }
    root.insert("run".into(), extra);
    serde_json::to_string_pretty(&serde_json::Value::Object(root)).expect("serialises")
}

/// A figure's mean and spread over the folds of a cross-validation, for one head (state group or
/// action group).
pub fn over_folds(cv: &CvReport, group: &str) -> Result<(f64, f64)> {
    let s = cv.group(group).with_context(|| format!("the cross-validation has no `{group}` head"))?;
    Ok((s.mean_mae, s.std_mae))
}

/// The unit suffix of an MAE key (`fm.<group>.mae<suffix>`, and the thesis's `fm_mae_<group><suffix>`).
pub fn mae_suffix(unit: &str) -> &'static str {
    match unit {
        "m" => "_m",
        "rad" => "_rad",
        _ => "",
    }
}

/// The FM's MAE per head and the monolithic IM's joint and magnet MAE over the folds, beside the
/// thesis's figures under `thesis` (`experiment_2`: `fm_mae_<group><suffix>`, `im_mae_joints_rad`,
/// `im_mae_magnet`). Keys `fm.<group>.mae<suffix>`, `im.joints.mae_rad`, `im.magnet.mae`.
pub fn fm_im_rows(fm: &CvReport, im: &CvReport, layout: &Layout, thesis: &str) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (group, _) in layout.state_groups() {
        let suffix = mae_suffix(&group.unit);
        let (m, s) = over_folds(fm, &group.name)?;
        let key = format!("fm.{}.mae{suffix}", group.name);
        let thesis_key = format!("{thesis}.fm_mae_{}{suffix}", group.name);
        rows.push(Row::new(&key, &format!("FM {} MAE", group.name), m).spread(s).unit(&group.unit).thesis(&thesis_key));
    }
    for (head, label, key, unit) in
        [(JOINTS, "IM joint actions MAE", "joints.mae_rad", "rad"), (MAGNET, "IM magnet action MAE", "magnet.mae", "1")]
    {
        let (m, s) = over_folds(im, head)?;
        let thesis_key = format!("{thesis}.im_mae_{}", key.replace(".mae", ""));
        rows.push(Row::new(&format!("im.{key}"), label, m).spread(s).unit(unit).thesis(&thesis_key));
    }
    Ok(rows)
}

/// The trivial forward model s(t+1) = s(t), per state group (angles on wrapped differences), over
/// every transition of `data`: the FM must beat it by far. Keys `baseline.no_change.<group>.mae`.
pub fn no_change_rows(data: &Transitions) -> Vec<Row> {
    let mut rows = Vec::new();
    for (group, range) in data.layout.state_groups() {
        let (mut sum, mut n) = (0.0, 0usize);
        for r in 0..data.len() {
            let (s, s1) = (data.states.row(r), data.next_states.row(r));
            for c in range.clone() {
                sum += causarm_layout::feature_error(group.kind, f64::from(s1[c]), f64::from(s[c])).abs();
                n += 1;
            }
        }
        rows.push(
            Row::new(
                &format!("baseline.no_change.{}.mae", group.name),
                &format!("baseline s(t+1) = s(t): {}", group.name),
                sum / n.max(1) as f64,
            )
            .unit(&group.unit),
        );
    }
    rows
}

/// The trivial inverse model a(t) = 0, per action group, over every transition of `data`: the mean
/// |a| an IM must beat. Keys `baseline.zero_action.<group>.mae`.
pub fn zero_action_rows(data: &Transitions) -> Vec<Row> {
    data.layout
        .action
        .iter()
        .filter_map(|group| Some((group, data.layout.action_range(&group.name)?)))
        .map(|(group, range)| {
            let (mut sum, mut n) = (0.0, 0usize);
            for r in 0..data.len() {
                sum += data.actions.row(r)[range.clone()].iter().map(|a| f64::from(*a).abs()).sum::<f64>();
                n += range.len();
            }
            Row::new(
                &format!("baseline.zero_action.{}.mae", group.name),
                &format!("baseline a(t) = 0: {}", group.name),
                sum / n.max(1) as f64,
            )
            .unit(&group.unit)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_headline_quotes_the_report_rows_by_key() {
        let rows = [
            Row::new("fm.a.mae_m", "FM a MAE (note 1)", 0.0021)
                .spread(1e-4)
                .unit("m")
                .thesis("experiment_1.fm_mae_effector_m"),
            Row::new("plan.x.closed.success", "x", 0.45).unit("share"),
        ];
        let h = Headline::pick("FM test MAE", &rows, &[("fm.a.mae_m", "a")]).unwrap();
        assert_eq!(h.figures[0].ours, 0.0021);
        assert_eq!(h.to_string(), "FM test MAE: a 0.00210 ± 0.000100 m (thesis 0.00200)");
        let two = Headline::pick("success", &rows, &[("plan.x.closed.success", "x"), ("fm.a.mae_m", "a")]).unwrap();
        assert_eq!(two.to_string(), "success: x 45%, a 0.00210 ± 0.000100 m (thesis 0.00200)");
        assert_eq!(
            [0.0, 0.0123, 12.345, 1234.5, 5e-5, 2e6].map(short_value),
            ["0", "0.0123", "12.3", "1234", "5.00e-5", "2.00e6"]
        );
        let err = Headline::pick("t", &rows, &[("fm.b.mae_m", "b")]).unwrap_err();
        assert!(err.to_string().contains("fm.b.mae_m"), "{err}");
    }

    #[test]
    fn rows_are_judged_against_the_thesis_within_their_spread() {
        let t = Thesis::of("experiment_1.fm_mae_effector_m");
        let row = |v: f64| Row::new("k", "FM effector", v).unit("m").thesis("experiment_1.fm_mae_effector_m");
        let t = table(&[
            row(t / 2.0),
            row(t * 1.5).spread(1e-4),
            row(t * 1.05).spread(0.2 * t),
            row(t * 0.95).spread(0.2 * t),
        ]);
        let verdicts: Vec<&str> =
            t.lines().skip(2).map(|l| l.trim_end_matches(" |").rsplit("| ").next().unwrap()).collect();
        assert_eq!(verdicts, ["yes", "no", "level", "level"], "{t}");
        let higher = Row::new("s", "success", 0.9).thesis("experiment_1.fm_mae_effector_m").higher_is_better();
        assert!(table(&[higher]).contains("| yes |"));
        let baseline =
            Row::new("b", "theta = 0", 0.2).unit("rad").thesis("experiment_1.im_theta_zero_mae_rad").baseline();
        let t = table(std::slice::from_ref(&baseline));
        assert!(t.contains("n/a (a baseline)") && !t.contains("| yes |"), "{t}");
        let json: serde_json::Value = serde_json::from_str(&metrics_json(&[baseline], serde_json::json!({}))).unwrap();
        assert_eq!(json["metrics"]["b"]["baseline"], true);
        assert_eq!(json["metrics"]["b"]["thesis"], 0.457);
    }

    #[test]
    #[should_panic(expected = "experiment_1.no_such_figure")]
    fn a_thesis_key_the_file_lacks_is_refused() {
        let _ = Row::new("k", "x", 1.0).thesis("experiment_1.no_such_figure");
    }
}
