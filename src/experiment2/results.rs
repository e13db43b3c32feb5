//! What experiment 2's stages find: plain records, saved under `models/` and read by the
//! reduction and the report.

use crate::pipeline::{FmResults, ImResults};
use causarm_layout::Layout;
use causarm_models::CvReport;
use serde::{Deserialize, Serialize};

/// Knowledge extraction on fold 0's FM.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct ExplainResults {
    /// The explained rows: `(episode, step)` of held-out transitions, in order.
    pub(super) rows: Vec<(u64, u32)>,
    /// The model's input and output column names.
    pub(super) inputs: Vec<String>,
    pub(super) outputs: Vec<String>,
    /// Background rows of DeepSHAP and of KernelSHAP.
    pub(super) background_rows: usize,
    pub(super) kernel_background_rows: usize,
    /// DeepSHAP's mean |phi| over all explained rows, `[input][output]`.
    pub(super) deep: Vec<f64>,
    /// DeepSHAP's largest efficiency gap (|sum phi - (f(x) - E f)|).
    pub(super) deep_efficiency_gap: f64,
    pub(super) deep_wall_s: f64,
    /// On the first `kernel_rows` rows against KernelSHAP's background: KernelSHAP's and
    /// DeepSHAP's mean |phi|, and their agreement.
    pub(super) kernel_rows: usize,
    pub(super) kernel: Vec<f64>,
    pub(super) deep_on_kernel_rows: Vec<f64>,
    pub(super) kernel_wall_s: f64,
    pub(super) agreement: AgreementRecord,
}

/// [`causarm_explain::Agreement`], saved.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub(super) struct AgreementRecord {
    pub(super) spearman: f64,
    pub(super) pearson: f64,
    pub(super) max_abs_diff: f64,
    pub(super) max_rel_diff: f64,
}

/// The interventions in the simulator on the explained rows.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct InterventionResults {
    /// One label per intervention (`a_0` ... `a_6`, `a_mgt`, then the colour control).
    pub(super) labels: Vec<String>,
    /// Mean |change| of each output, `[intervention][output]`, over all explained rows.
    pub(super) map: Vec<f64>,
    /// The same over the KernelSHAP rows.
    pub(super) map_kernel_rows: Vec<f64>,
    /// Steps whose un-intervened re-simulation reproduced the recorded s(t+1) bit for bit.
    pub(super) exact_restores: usize,
    pub(super) steps: usize,
    pub(super) capture_wall_s: f64,
    pub(super) wall_s: f64,
}

/// The magnet's switches, explained and undone. The thesis reads a_mgt's effect on o_z off the
/// rows where the magnet switches ("prevalently null ... however, when it does, it significantly
/// contributes to o_z"); the mean over all explained rows, in which a_mgt is almost always 0,
/// cannot show that, so these rows are explained on their own.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct SwitchResults {
    /// Fold 0's held-out transitions whose magnet action is a switch (a_mgt = +-1): all of them,
    /// or `explain.rows` of them evenly spaced, `(episode, step)`.
    pub(super) rows: Vec<(u64, u32)>,
    /// The share of fold 0's held-out transitions that switch the magnet.
    pub(super) switch_share: f64,
    /// a_mgt's row of DeepSHAP's mean |phi| over these rows (against the same background as the
    /// explained rows), `[output]`.
    pub(super) deep: Vec<f64>,
    /// The same by KernelSHAP, over the first `kernel_rows` of them.
    pub(super) kernel: Vec<f64>,
    pub(super) kernel_rows: usize,
    /// The simulator's: mean |change of s(t+1)| when the switch is undone (the magnet kept as it
    /// was) in the restored state, `[output]`.
    pub(super) sim: Vec<f64>,
}

/// What the stages found, for the report.
pub(super) struct Results {
    pub(super) fm: FmResults,
    pub(super) im: ImResults,
    pub(super) explain: ExplainResults,
    pub(super) interventions: InterventionResults,
    pub(super) switches: SwitchResults,
    pub(super) reduction: ReductionResults,
}

/// The state reduction: FM and IM retrained over the folds on the reduced layout, beside the
/// full models.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct ReductionResults {
    /// The columns dropped (state, action and command), each with why
    /// ([`super::reduce::unrelated_columns`]).
    pub(super) dropped: Vec<(String, String)>,
    /// The reduced layout (also `models/reduced_layout.json`).
    pub(super) layout: Layout,
    pub(super) fm: CvReport,
    pub(super) im: CvReport,
    /// Trainable parameters of the reduced and of the full models.
    pub(super) fm_params: usize,
    pub(super) im_params: usize,
    pub(super) full_fm_params: usize,
    pub(super) full_im_params: usize,
    pub(super) wall_s: f64,
}
