//! Experiment 2's model stages: the FM over the folds and on all data, the monolithic IM over the
//! folds, knowledge extraction (DeepSHAP and KernelSHAP of fold 0's FM, with its figures) and the
//! interventions in the simulator. Each stage's result is saved under `models/` and reused on a
//! rerun ([`crate::pipeline`]); training jobs are saved under `models/jobs/`.

use super::Exp2Config;
use super::results::{AgreementRecord, ExplainResults, InterventionResults, ReductionResults, Results, SwitchResults};
use crate::intervention::{
    CapturedStep, Intervention, capture_steps, draw_interventions, interventional_map, resimulate_all,
};
use crate::jobs::{self, Cost, Graph, Job, entered};
use crate::pipeline::{
    ExperimentContext, FM_JOB, IM_JOB, ImResults, ImVariant, Job as ModelJob, StageContext, Task, counter, fm_fold_job,
    fm_graph, fm_stage, fold_fm_path, im_cv, im_fold_job, im_fold_jobs, im_graph, im_graph_jobs, load_json, load_model,
    wanted_job, write_atomic,
};
use crate::shap::{deep_shap, kernel_shap};
use anyhow::{Context as _, Result, bail, ensure};
use causarm_dataset::{Fold, Transitions};
use causarm_explain::{Attributions, FeatureNames, KernelOptions, Matrix, heat_map_agreement};
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::{
    CvReport, DenseChainExport, ForwardModel, ImKind, InverseModel, Metrics, TrainConfig, TrainReport, cpu_threads,
    fold_data, fold_seed, run_jobs,
};
use causarm_sim::MagnetSwitch;
use std::time::Instant;

/// The stages' inputs: those every experiment has, and experiment 2's config.
pub(super) type Context<'a> = ExperimentContext<'a, Exp2Config>;

/// Runs every stage (each reused when done before).
pub(super) fn run_stages(cx: &Context) -> Result<Results> {
    let m = &cx.config.models;
    let models = cx.run.models()?;
    let s = cx.scope;
    // As one job of the run, the walk enters only the stages that job is or needs.
    let fm = s.wants(FM_JOB).then(|| fm_stage(cx, &m.fm, &m.fm_train)).transpose()?;
    let im = wanted_job(s, IM_JOB, &models.join("im_cv.json"), || im_stage(cx))?;
    let explain: Option<ExplainResults> =
        wanted_job(s, EXPLAIN_JOB, &models.join("explain.json"), || explain_stage(cx))?;
    let interventions: Option<InterventionResults> =
        wanted_job(s, INTERVENTIONS_JOB, &models.join("interventions.json"), || {
            intervention_stage(cx, entered(explain.as_ref(), EXPLAIN_JOB)?)
        })?;
    let switches: Option<SwitchResults> =
        wanted_job(s, SWITCHES_JOB, &models.join("switches.json"), || switch_stage(cx))?;
    let reduction: Option<ReductionResults> = wanted_job(s, REDUCTION_JOB, &models.join("reduction.json"), || {
        let explain = entered(explain.as_ref(), EXPLAIN_JOB)?;
        reduction_stage(cx, explain, entered(interventions.as_ref(), INTERVENTIONS_JOB)?)
    })?;
    Ok(Results {
        fm: entered(fm, FM_JOB)?.1,
        im: entered(im, IM_JOB)?,
        explain: entered(explain, EXPLAIN_JOB)?,
        interventions: entered(interventions, INTERVENTIONS_JOB)?,
        switches: entered(switches, SWITCHES_JOB)?,
        reduction: entered(reduction, REDUCTION_JOB)?,
    })
}

const EXPLAIN_JOB: &str = "explain";
const INTERVENTIONS_JOB: &str = "interventions";
const SWITCHES_JOB: &str = "switches";
/// The reduction (`models/reduction.json`), which holds the FMs and IMs of the reduced layout.
const REDUCTION_JOB: &str = "reduction";

fn reduced_fm_job(fold: usize) -> String {
    format!("{REDUCTION_JOB}/fm/fold{fold}")
}

/// The stages' jobs and what each waits for.
pub(super) fn graph(g: &mut Graph, config: &Exp2Config) {
    let m = &config.models;
    let layout = causarm_layout::Layout::experiment_2();
    let rows = (config.datagen.episodes as usize * config.routine.steps_per_episode) * 4 / 5;
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let data = [jobs::DATA_MERGE.to_owned()];
    let fm_params = jobs::fm_params(&m.fm.trunk, &m.fm.head, sd + ad, sd, layout.state_groups().count());
    let fm_cost = Cost::REFERENCE.train(m.fm_train.epochs, rows, fm_params);
    fm_graph(g, m.folds, fm_cost, &data);
    let im_cost = Cost::REFERENCE.train(m.im_train.epochs, rows, jobs::dense_params(2 * sd, &m.im.hidden, ad));
    im_graph(g, m.folds, &[IM_NAME], |_| im_cost, &data);
    // Knowledge extraction explains fold 0's FM.
    let fold0_fm = [fm_fold_job(0)];
    let e = &m.explain;
    let shap = Cost::REFERENCE.train(1, e.rows * (e.background_rows + e.kernel_samples.unwrap_or(2048)), fm_params);
    let files = ["explain.json", "shap_inputs.npy", "shap_deep.npy", "shap_deep.labels.json"];
    let files = files.iter().chain(&["shap_kernel.npy", "shap_kernel.labels.json"]).map(|f| format!("models/{f}"));
    // SHAP and the replays run on the job's threads.
    g.add("explain", vec![Job::new(EXPLAIN_JOB, &files.collect::<Vec<_>>(), shap).threads(2)], &fold0_fm);
    let steps = (e.rows * config.routine.steps_per_episode) as u64;
    let interventions =
        Job::new(INTERVENTIONS_JOB, &["models/interventions.json".into()], Cost::REFERENCE.sim(steps)).threads(2);
    g.add("explain", vec![interventions], &[EXPLAIN_JOB.to_owned()]);
    g.add("explain", vec![Job::new(SWITCHES_JOB, &["models/switches.json".into()], shap).threads(2)], &fold0_fm);
    // The reduced layout comes from both explanations.
    let basis = [EXPLAIN_JOB.to_owned(), INTERVENTIONS_JOB.to_owned()];
    let reduced = format!("reduced_{IM_NAME}");
    let mut children =
        g.add("reduction", im_graph_jobs(REDUCTION_JOB, m.folds, &[reduced.as_str()], |_| im_cost), &basis);
    let fm_jobs = (0..m.folds)
        .map(|i| {
            let stem = format!("models/jobs/fm_reduced-fold{i}");
            Job::new(reduced_fm_job(i), &[format!("{stem}.ckpt"), format!("{stem}.json")], fm_cost)
        })
        .collect();
    children.extend(g.add("reduction", fm_jobs, &basis));
    // Beside its own models, the reduction reads the full FM's and IM's of fold 0 (their sizes).
    children.extend([fm_fold_job(0), im_fold_job(IM_JOB, IM_NAME, 0)]);
    let files = ["models/reduction.json".to_owned(), "models/reduced_layout.json".to_owned()];
    g.add("reduction", vec![Job::new(REDUCTION_JOB, &files, 1.0)], &children);
}

/// The monolithic IM's name in its jobs' files (`reduced_` before it for the reduced layout's).
const IM_NAME: &str = "monolithic_adamw";

fn im_stage(cx: &Context) -> Result<ImResults> {
    let m = &cx.config.models;
    let variant = ImVariant { name: IM_NAME, kind: ImKind::Monolithic, config: &m.im, train: &m.im_train };
    im_cv(cx, variant, &[JOINTS, MAGNET])
}

/// The model inputs `[s(t), a(t)]` of the transitions at `indices`, in `f64`.
pub fn inputs(data: &Transitions, indices: &[usize]) -> Result<Matrix> {
    let (ns, na) = (data.layout.state_dim(), data.layout.action_dim());
    let mut v = Vec::with_capacity(indices.len() * (ns + na));
    for &i in indices {
        ensure!(i < data.len(), "row {i} is out of range: the data have {} transitions", data.len());
        v.extend(data.states.row(i).iter().chain(data.actions.row(i)).map(|&x| f64::from(x)));
    }
    Ok(Matrix::new(indices.len(), ns + na, v)?)
}

/// `n` indices spread evenly over `of` (all of them if `n` is larger).
fn evenly_spaced(of: &[usize], n: usize) -> Vec<usize> {
    let n = n.min(of.len());
    (0..n).map(|k| of[k * of.len() / n]).collect()
}

/// The explanation's background: `n` rows drawn from the training rows, refused when there are
/// fewer.
pub fn background(data: &Transitions, train: &[usize], n: usize, seed: u64) -> Result<Matrix> {
    ensure!(
        n <= train.len(),
        "a background of {n} rows was asked for, but the training split has only {} transitions; lower \
         models.explain.background_rows",
        train.len()
    );
    Ok(inputs(data, train)?.sample_rows(n, seed))
}

fn explain_fold<'a>(cx: &'a Context) -> Result<&'a Fold> {
    cx.folds.first().context("knowledge extraction needs fold 0, and there are no folds")
}

/// The FM of fold 0 (trained on its training split by the FM stage).
fn fold0_fm(cx: &Context) -> Result<ForwardModel> {
    let path = fold_fm_path(cx.run, explain_fold(cx)?.index)?;
    match load_model(&path, |p| ForwardModel::load_for(p, &cx.data.layout, cx.device))? {
        Some(fm) => Ok(fm),
        None => bail!(
            "{} is missing (the FM stage keeps each fold's model); delete {} to retrain that fold",
            path.display(),
            path.with_extension("json").display()
        ),
    }
}

/// What both SHAP methods explain with: fold 0's FM as a dense chain, DeepSHAP's background of
/// training rows, KernelSHAP's smaller one drawn from it, and KernelSHAP's options.
struct Explainer {
    export: DenseChainExport,
    bg: Matrix,
    bgk: Matrix,
    options: KernelOptions,
}

impl Explainer {
    fn new(cx: &Context, fold: &Fold) -> Result<Self> {
        let e = &cx.config.models.explain;
        let export = fold0_fm(cx)?.export_dense_chain();
        let bg = background(cx.data, &fold.train, e.background_rows, e.seed)?;
        let bgk = bg.sample_rows(e.kernel_background_rows, e.seed);
        Ok(Explainer { export, bg, bgk, options: KernelOptions { n_samples: e.kernel_samples, seed: e.seed } })
    }
}

/// The `(episode, step)` of each transition of `rows`, as the simulator's replay wants them.
fn replay_targets(data: &Transitions, rows: &[usize]) -> Vec<(u64, usize)> {
    rows.iter().map(|&i| (data.episode[i], data.step[i] as usize)).collect()
}

fn explain_stage(cx: &Context) -> Result<ExplainResults> {
    let e = &cx.config.models.explain;
    let fold = explain_fold(cx)?;
    let rows = evenly_spaced(&fold.test, e.rows);
    ensure!(rows.len() >= 2, "fold 0's held-out split has {} transitions; at least 2 are needed", rows.len());
    let x = inputs(cx.data, &rows)?;
    let Explainer { export, bg, bgk, options } = Explainer::new(cx, fold)?;
    let bar = (cx.progress)(&Task::new("SHAP", 2, "methods"));

    let t = Instant::now();
    let deep = deep_shap(&export, &x, &bg)?;
    let deep_wall_s = t.elapsed().as_secs_f64();
    bar(1);
    let k = e.kernel_rows.min(rows.len());
    let xk = x.select_rows(&(0..k).collect::<Vec<_>>())?;
    let t = Instant::now();
    let kernel = kernel_shap(&export, &xk, &bgk, &options)?;
    let kernel_wall_s = t.elapsed().as_secs_f64();
    bar(2);
    let deep_k = deep_shap(&export, &xk, &bgk)?;
    let a = heat_map_agreement(&deep_k.mean_abs(), &kernel.mean_abs())?;

    let names = super::relations::names(&export.input_columns, &export.output_columns);
    // The report draws the figures from these files.
    write_atomic(&cx.run.models()?.join(SHAP_INPUTS), npy_f64(&[x.rows(), x.cols()], x.as_slice()))?;
    save_tensor(cx, "shap_deep", &deep, &rows, &names)?;
    save_tensor(cx, "shap_kernel", &kernel, &rows[..k], &names)?;
    let episode_step = |i: &usize| (cx.data.episode[*i], cx.data.step[*i]);
    Ok(ExplainResults {
        rows: rows.iter().map(episode_step).collect(),
        inputs: export.input_columns.clone(),
        outputs: export.output_columns.clone(),
        background_rows: bg.rows(),
        kernel_background_rows: bgk.rows(),
        deep: deep.mean_abs().as_slice().to_vec(),
        deep_efficiency_gap: deep.efficiency_gap(),
        deep_wall_s,
        kernel_rows: k,
        kernel: kernel.mean_abs().as_slice().to_vec(),
        deep_on_kernel_rows: deep_k.mean_abs().as_slice().to_vec(),
        kernel_wall_s,
        agreement: AgreementRecord {
            spearman: a.spearman,
            pearson: a.pearson,
            max_abs_diff: a.max_abs_diff,
            max_rel_diff: a.max_rel_diff,
        },
    })
}

/// Writes an attribution tensor as `models/<name>.npy` (`[rows, inputs, outputs]`, little-endian
/// f64) and its labels as `models/<name>.labels.json` (inputs, outputs, the rows' episode and step).
fn save_tensor(cx: &Context, name: &str, phi: &Attributions, rows: &[usize], names: &FeatureNames) -> Result<()> {
    let models = cx.run.models()?;
    let shape = [phi.rows(), phi.inputs(), phi.outputs()];
    write_atomic(&models.join(format!("{name}.npy")), npy_f64(&shape, phi.as_slice()))?;
    let labels = serde_json::json!({
        "shape": shape,
        "axes": ["row", "input", "output"],
        "inputs": names.inputs(),
        "outputs": names.outputs(),
        "episode": rows.iter().map(|&i| cx.data.episode[i]).collect::<Vec<_>>(),
        "step": rows.iter().map(|&i| cx.data.step[i]).collect::<Vec<_>>(),
        "base_values": phi.base_values(),
        "predictions": phi.predictions(),
    });
    write_atomic(&models.join(format!("{name}.labels.json")), serde_json::to_string_pretty(&labels)?)
}

/// The explained rows' inputs `[s(t), a(t)]` (`models/shap_inputs.npy`, `[rows, inputs]`).
pub(super) const SHAP_INPUTS: &str = "shap_inputs.npy";

/// The shape and values of a NumPy `.npy` file of little-endian f64 in C order, as [`npy_f64`]
/// writes it; anything else is an error naming the file.
pub fn read_npy_f64(path: &std::path::Path) -> Result<(Vec<usize>, Vec<f64>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = |why: &str| anyhow::anyhow!("{} is not a little-endian f64 .npy file ({why})", path.display());
    ensure!(bytes.len() >= 10 && bytes.starts_with(b"\x93NUMPY\x01\x00"), bad("no .npy 1.0 header"));
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(bytes.get(10..10 + len).ok_or_else(|| bad("truncated header"))?)
        .map_err(|_| bad("header is not text"))?;
    ensure!(header.contains("'descr': '<f8'") && header.contains("'fortran_order': False"), bad("not <f8, C order"));
    let dims = header.split("'shape': (").nth(1).and_then(|r| r.split(')').next()).ok_or_else(|| bad("no shape"))?;
    let shape = dims
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.parse::<usize>().map_err(|_| bad("shape")))
        .collect::<Result<Vec<_>>>()?;
    let data = &bytes[10 + len..];
    ensure!(data.len() == 8 * shape.iter().product::<usize>(), bad("the data do not fill the shape"));
    Ok((shape, data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect()))
}

/// A NumPy `.npy` file (format 1.0) of little-endian f64 values in C order.
pub fn npy_f64(shape: &[usize], values: &[f64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 { format!("{},", dims[0]) } else { dims.join(", ") };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({tuple}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out
}

fn intervention_stage(cx: &Context, explain: &ExplainResults) -> Result<InterventionResults> {
    let fold = explain_fold(cx)?;
    let rows = evenly_spaced(&fold.test, cx.config.models.explain.rows);
    let wanted = replay_targets(cx.data, &rows);
    ensure!(
        wanted.iter().map(|&(e, s)| (e, s as u32)).eq(explain.rows.iter().copied()),
        "the explained rows in explain.json are not this run's; delete it to redo knowledge extraction"
    );
    let bar = (cx.progress)(&Task::new("interventions", 2, "phases"));
    let t = Instant::now();
    let captured: Vec<CapturedStep> = capture_steps(&cx.config.routine, cx.config.seed, &wanted)?;
    let capture_wall_s = t.elapsed().as_secs_f64();
    bar(1);
    let (labels, lists) = draw_interventions(cx.data, &fold.train, &captured, cx.config.models.explain.seed)?;
    let t = Instant::now();
    let resimulated = resimulate_all(&cx.config.routine, &captured, &lists)?;
    let wall_s = t.elapsed().as_secs_f64();
    bar(2);
    let exact_restores = rows
        .iter()
        .zip(&resimulated)
        .filter(|(i, (base, _))| {
            let recorded = cx.data.next_states.row(**i);
            base.len() == recorded.len() && base.iter().zip(recorded).all(|(b, r)| (*b as f32).to_bits() == r.to_bits())
        })
        .count();
    let layout = &cx.data.layout;
    let k = explain.kernel_rows.min(resimulated.len());
    Ok(InterventionResults {
        labels,
        map: interventional_map(layout, &resimulated),
        map_kernel_rows: interventional_map(layout, &resimulated[..k]),
        exact_restores,
        steps: resimulated.len(),
        capture_wall_s,
        wall_s,
    })
}

fn switch_stage(cx: &Context) -> Result<SwitchResults> {
    let e = &cx.config.models.explain;
    let fold = explain_fold(cx)?;
    let layout = &cx.data.layout;
    let (_, magnet) = layout.require_action(MAGNET)?;
    let a_mgt = layout.state_dim() + magnet.start; // the FM's inputs are [s(t), a(t)]
    let switching: Vec<usize> =
        fold.test.iter().copied().filter(|&i| cx.data.actions.row(i)[magnet.start].abs() > 0.5).collect();
    let switch_share = switching.len() as f64 / fold.test.len().max(1) as f64;
    let rows = evenly_spaced(&switching, e.rows);
    let episode_step = |i: &usize| (cx.data.episode[*i], cx.data.step[*i]);
    if rows.is_empty() {
        let (rows, deep, kernel, sim) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        return Ok(SwitchResults { rows, switch_share, deep, kernel, kernel_rows: 0, sim });
    }
    let bar = (cx.progress)(&Task::new("magnet switches", 3, "methods"));
    let Explainer { export, bg, bgk, options } = Explainer::new(cx, fold)?;
    let x = inputs(cx.data, &rows)?;
    let a_mgt_row = |phi: &Attributions| {
        let map = phi.mean_abs();
        (0..map.outputs()).map(|o| map.get(a_mgt, o)).collect::<Vec<f64>>()
    };
    let deep = a_mgt_row(&deep_shap(&export, &x, &bg)?);
    bar(1);
    let xk = x.select_rows(&(0..e.kernel_rows.min(rows.len())).collect::<Vec<_>>())?;
    let kernel = a_mgt_row(&kernel_shap(&export, &xk, &bgk, &options)?);
    bar(2);
    let captured = capture_steps(&cx.config.routine, cx.config.seed, &replay_targets(cx.data, &rows))?;
    let undo = vec![vec![Intervention::Magnet(MagnetSwitch::Keep)]; captured.len()];
    let sim = interventional_map(layout, &resimulate_all(&cx.config.routine, &captured, &undo)?);
    bar(3);
    let kernel_rows = xk.rows();
    Ok(SwitchResults { rows: rows.iter().map(episode_step).collect(), switch_share, deep, kernel, kernel_rows, sim })
}

fn reduction_stage(
    cx: &Context,
    explain: &ExplainResults,
    interventions: &InterventionResults,
) -> Result<ReductionResults> {
    let m = &cx.config.models;
    let dropped = super::reduce::unrelated_columns(&cx.data.layout, explain, interventions)?;
    let names: Vec<String> = dropped.iter().map(|(c, _)| c.clone()).collect();
    let layout = super::reduce::reduced_layout(&cx.data.layout, &names)?;
    let data = super::reduce::project(cx.data, &layout)?;
    let rcx = StageContext { data: &data, ..cx.stage };
    let name = format!("reduced_{IM_NAME}");
    let variant = ImVariant { name: &name, kind: ImKind::Monolithic, config: &m.im, train: &m.im_train };
    let ims = im_fold_jobs(&rcx, REDUCTION_JOB, &[variant])?;
    let jobs = cx.run.jobs()?;
    let (folds, device) = (cx.folds, cx.device);
    let job = |i: usize| ModelJob::new(&jobs, &format!("fm_reduced-fold{i}"));
    let ids: Vec<String> = folds.iter().map(|f| reduced_fm_job(f.index)).collect();
    let done: Vec<bool> = folds.iter().map(|f| job(f.index).is_done()).collect();
    let todo = cx.scope.select(&ids, &done)?;
    let tick = counter((cx.progress)(&Task::new("reduced FM", (todo.len() * m.fm_train.epochs) as u64, "epochs")));
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        let fold = &folds[todo[k]];
        let (tr, te) = fold_data(&data, fold)?;
        let train = TrainConfig { seed: fold_seed(m.fm_train.seed, fold.index), ..m.fm_train.clone() };
        let (fm, report) = ForwardModel::train(&tr, &m.fm, &train, device, &|_, _| tick())?;
        job(fold.index).finish(|p| Ok(fm.save(p)?), (fm.evaluate(&te)?, report, fm.flat_weights().len()))?;
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    write_atomic(&cx.run.models()?.join("reduced_layout.json"), layout.to_json())?;
    let fms = folds
        .iter()
        .map(|f| {
            let record = job(f.index).record;
            load_json::<(Metrics, TrainReport, usize)>(&record)?.with_context(|| {
                format!("{} is missing: job {} has not run", record.display(), reduced_fm_job(f.index))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let wall_s = fms.iter().map(|f| f.1.wall_s).chain(ims.iter().map(|(_, r)| r.wall_s)).sum();
    let fm_params = fms.first().map_or(0, |f| f.2);
    let (fm_metrics, fm_reports) = fms.into_iter().map(|(m, r, _)| (m, r)).unzip();
    let im_params = ims.first().map_or(0, |(im, _)| im.flat_weights().len());
    let mut im_metrics = Vec::new();
    let mut im_reports = Vec::new();
    for (fold, (im, report)) in cx.folds.iter().zip(ims) {
        im_metrics.push(im.evaluate(&fold_data(&data, fold)?.1)?);
        im_reports.push(report);
    }
    let full_im = jobs.join(format!("im-{IM_NAME}-fold{}.ckpt", explain_fold(cx)?.index));
    let full_im = InverseModel::load_for(&full_im, &cx.data.layout, cx.device)
        .with_context(|| format!("loading {} (the IM stage keeps each fold's model)", full_im.display()))?;
    Ok(ReductionResults {
        dropped,
        layout,
        fm: CvReport::new(fm_metrics, fm_reports),
        im: CvReport::new(im_metrics, im_reports),
        fm_params,
        im_params,
        full_fm_params: fold0_fm(cx)?.flat_weights().len(),
        full_im_params: full_im.flat_weights().len(),
        wall_s,
    })
}
