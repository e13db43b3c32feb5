//! Experiment 3's model stages: the FM over the folds and on all data and the monolithic IM over
//! the folds (through the shared stages of [`crate::pipeline`]). Each stage's result is saved
//! under `models/` and reused on a rerun; training jobs are saved under `models/jobs/`.

use super::Exp3Config;
use crate::pipeline::{ExperimentContext, FmResults, ImResults, ImVariant, cached_json, fm_stage, im_cv};
use anyhow::Result;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::ImKind;

/// The stages' inputs: those every experiment has, and experiment 3's config.
pub(super) type Context<'a> = ExperimentContext<'a, Exp3Config>;

/// The monolithic IM's name in its jobs' files.
const IM_NAME: &str = "monolithic_adamw";

/// What the stages found, for the report.
pub(super) struct Results {
    pub(super) fm: FmResults,
    pub(super) im: ImResults,
}

/// Runs every stage (each reused when done before).
pub(super) fn run_stages(cx: &Context) -> Result<Results> {
    let m = &cx.config.models;
    let (_fm, fm) = fm_stage(cx, &m.fm, &m.fm_train)?;
    let im = cached_json(&cx.run.models()?.join("im_cv.json"), || {
        let variant = ImVariant { name: IM_NAME, kind: ImKind::Monolithic, config: &m.im, train: &m.im_train };
        im_cv(cx, variant, &[JOINTS, MAGNET])
    })?;
    Ok(Results { fm, im })
}
