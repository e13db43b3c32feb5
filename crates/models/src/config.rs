//! Plain, serde-able configurations of the models and their training. Every struct has public
//! fields, a `Default` (this crate's recommended setting), thesis presets where the thesis gives
//! numbers, and a `validate` that names the field at fault.

use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};

/// The elementwise nonlinearity after a dense layer (also the activation of an exported layer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `f(z) = z`.
    Identity,
    /// `f(z) = max(z, 0)`.
    Relu,
    /// `f(z) = tanh(z)`.
    Tanh,
    /// `f(z) = 1 / (1 + exp(-z))`.
    Sigmoid,
}

impl Activation {
    /// `f(z)` in `f64` (the reference the export is checked against).
    pub fn apply(self, z: f64) -> f64 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Tanh => z.tanh(),
            Activation::Sigmoid => 1.0 / (1.0 + (-z).exp()),
        }
    }
}

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// Adam; a non-zero `weight_decay` is added to the gradient (L2, coupled), as in PyTorch's `Adam`.
    Adam,
    /// AdamW: decoupled weight decay (Loshchilov & Hutter), as in PyTorch's `AdamW`.
    AdamW,
}

/// Optimiser settings. Defaults are PyTorch's (`lr = 1e-3`, betas 0.9/0.999, `eps = 1e-8`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Adam or AdamW.
    pub kind: OptimizerKind,
    /// The (initial) learning rate.
    pub learning_rate: f64,
    /// Weight decay (L2 for Adam, decoupled for AdamW); 0 for none.
    pub weight_decay: f64,
    /// First-moment decay.
    pub beta_1: f64,
    /// Second-moment decay.
    pub beta_2: f64,
    /// Added to the second-moment root for stability.
    pub epsilon: f64,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerConfig {
            kind: OptimizerKind::Adam,
            learning_rate: 1e-3,
            weight_decay: 0.0,
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-8,
        }
    }
}

impl OptimizerConfig {
    /// Adam with this learning rate, otherwise defaults.
    pub fn adam(learning_rate: f64) -> Self {
        OptimizerConfig { learning_rate, ..Self::default() }
    }

    /// AdamW with this learning rate and weight decay, otherwise defaults.
    pub fn adamw(learning_rate: f64, weight_decay: f64) -> Self {
        OptimizerConfig { kind: OptimizerKind::AdamW, learning_rate, weight_decay, ..Self::default() }
    }

    fn validate(&self, prefix: &str) -> Result<()> {
        let f = |name: &str| format!("{prefix}.{name}");
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(invalid(&f("learning_rate"), format!("must be positive, is {}", self.learning_rate)));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(invalid(&f("weight_decay"), format!("must be >= 0, is {}", self.weight_decay)));
        }
        for (name, b) in [("beta_1", self.beta_1), ("beta_2", self.beta_2)] {
            if !(0.0..1.0).contains(&b) {
                return Err(invalid(&f(name), format!("must be in [0, 1), is {b}")));
            }
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(invalid(&f("epsilon"), format!("must be positive, is {}", self.epsilon)));
        }
        Ok(())
    }
}

/// How the learning rate moves over training (per optimiser step).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// The learning rate stays as configured (the thesis).
    Constant,
    /// Half a cosine from the learning rate down to `final_fraction` of it at the last step.
    Cosine {
        /// The final learning rate as a fraction of the initial one.
        final_fraction: f64,
    },
}

impl LrSchedule {
    /// The learning-rate factor at `step` of `total` steps.
    pub fn factor(self, step: usize, total: usize) -> f64 {
        match self {
            LrSchedule::Constant => 1.0,
            LrSchedule::Cosine { final_fraction } => {
                let p = if total <= 1 { 1.0 } else { step as f64 / (total - 1) as f64 };
                final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
            }
        }
    }
}

/// Training settings: optimiser, epochs, batch size, schedule and seed. The seed fixes the initial
/// weights and the batch order, so the same seed gives the same weights whatever the thread count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training data.
    pub epochs: usize,
    /// Transitions per optimiser step (the last batch of an epoch may be smaller).
    pub batch_size: usize,
    /// The optimiser.
    pub optimizer: OptimizerConfig,
    /// The learning-rate schedule.
    pub schedule: LrSchedule,
    /// Seeds the initial weights and the shuffling.
    pub seed: u64,
    /// Stop on the loss of watched data (off: every epoch runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub early_stopping: Option<crate::EarlyStopping>,
}

impl Default for TrainConfig {
    /// This crate's forward-model recipe: Adam 3e-3 with a cosine decay to 1 % over 200 epochs of
    /// batches of 256.
    fn default() -> Self {
        TrainConfig {
            epochs: 200,
            batch_size: 256,
            optimizer: OptimizerConfig::adam(3e-3),
            schedule: LrSchedule::Cosine { final_fraction: 0.01 },
            seed: 0,
            early_stopping: None,
        }
    }
}

impl TrainConfig {
    /// This crate's inverse-model recipe: the forward model's schedule (3e-3 decayed to 1 % on a
    /// cosine over 200 epochs of batches of 256) with the thesis's AdamW (weight decay 0.004), in
    /// place of the thesis's constant rate of 1e-3.
    pub fn inverse_model() -> Self {
        TrainConfig { optimizer: OptimizerConfig::adamw(3e-3, 0.004), ..Self::default() }
    }

    /// The thesis's kinematic FM training: Adam 1e-3, 60 epochs, batch 2048, constant rate.
    pub fn thesis_fm() -> Self {
        TrainConfig {
            epochs: 60,
            batch_size: 2048,
            optimizer: OptimizerConfig::adam(1e-3),
            schedule: LrSchedule::Constant,
            seed: 0,
            early_stopping: None,
        }
    }

    /// The thesis's monolithic IM training (Table 5.2): AdamW(1e-3, 0.004), 1,000 epochs. Its
    /// batch size is not given; 2048 as for the FM.
    pub fn thesis_im_monolithic() -> Self {
        TrainConfig {
            epochs: 1000,
            batch_size: 2048,
            optimizer: OptimizerConfig::adamw(1e-3, 0.004),
            schedule: LrSchedule::Constant,
            seed: 0,
            early_stopping: None,
        }
    }

    /// The thesis's base IM training (Table 5.2): Adam(1e-3), 100 epochs.
    pub fn thesis_im_base() -> Self {
        TrainConfig { epochs: 100, ..Self::thesis_fm() }
    }

    /// The thesis's pre-network training (Table 5.2): AdamW(1e-3, 0.004), 4,000 epochs.
    pub fn thesis_pre_network() -> Self {
        TrainConfig { epochs: 4000, ..Self::thesis_im_monolithic() }
    }

    /// The thesis's trajectory-model training (Section 5.3 and its code): Adam 1e-3, batch 256,
    /// 1,000 epochs, constant rate.
    pub fn thesis_tm() -> Self {
        TrainConfig { epochs: 1000, batch_size: 256, ..Self::thesis_fm() }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.epochs == 0 {
            return Err(invalid("train.epochs", "must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(invalid("train.batch_size", "must be at least 1"));
        }
        if self.early_stopping.is_some_and(|e| e.patience == 0) {
            return Err(invalid("train.early_stopping.patience", "must be at least 1"));
        }
        if let LrSchedule::Cosine { final_fraction } = self.schedule
            && !(final_fraction.is_finite() && (0.0..=1.0).contains(&final_fraction))
        {
            return Err(invalid("train.schedule.final_fraction", format!("must be in [0, 1], is {final_fraction}")));
        }
        self.optimizer.validate("train.optimizer")
    }
}

/// The forward model's architecture: `[s(t), a(t)]` -> shared trunk -> one head per state group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FmConfig {
    /// Widths of the shared trunk's hidden layers (may be empty: heads read the inputs).
    pub trunk: Vec<usize>,
    /// Widths of each head's hidden layers; every head ends in a linear layer of its group's size.
    pub head: Vec<usize>,
    /// The hidden layers' activation.
    pub activation: Activation,
    /// Predict the change `s(t+1) - s(t)` (angles wrapped) and add `s(t)`, instead of `s(t+1)`.
    pub predict_delta: bool,
    /// Give each head a linear bypass from the inputs (`head(x) = mlp_head(x) + W x`), so that the
    /// linear part of the dynamics (e.g. `theta(t+1) - theta(t) = a(t)`) need not be approximated
    /// by saturating units.
    pub linear_skip: bool,
    /// Smallest standard deviation used to normalise a column (a constant column is centred only).
    pub std_floor: f64,
}

impl Default for FmConfig {
    /// Trunk 128-128, heads of 64, tanh, predicting the change of state, with the linear bypass.
    fn default() -> Self {
        FmConfig {
            trunk: vec![128, 128],
            head: vec![64],
            activation: Activation::Tanh,
            predict_delta: true,
            linear_skip: true,
            std_floor: causarm_dataset::DEFAULT_STD_FLOOR,
        }
    }
}

impl FmConfig {
    /// The thesis's kinematic FM: trunk 30, heads of 20, tanh, predicting `s(t+1)` itself.
    pub fn thesis() -> Self {
        FmConfig {
            trunk: vec![30],
            head: vec![20],
            activation: Activation::Tanh,
            predict_delta: false,
            linear_skip: false,
            ..Self::default()
        }
    }

    /// Experiment 2's FM: this crate's recipe (change of state, linear bypass) at half the
    /// default's widths, trunk 64-64 and heads of 32 (22k parameters for its 31 inputs and 23
    /// outputs, against 81k). DeepSHAP's work grows with the product of neighbouring widths, so
    /// it needs about 3.5 times fewer multiply-adds per (row, background row) pair.
    pub fn experiment_2() -> Self {
        FmConfig { trunk: vec![64, 64], head: vec![32], ..Self::default() }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        check_widths("fm.trunk", &self.trunk)?;
        check_widths("fm.head", &self.head)?;
        check_floor("fm.std_floor", self.std_floor)
    }
}

/// An inverse model's architecture: one MLP from its inputs to its outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImConfig {
    /// Widths of the hidden layers.
    pub hidden: Vec<usize>,
    /// The hidden layers' activation (the thesis compares tanh and ReLU).
    pub activation: Activation,
    /// For the pre-network only: predict `theta(t+1) - theta(t)` and add `theta(t)`.
    pub residual: bool,
    /// A linear bypass from the inputs to the outputs, as [`FmConfig::linear_skip`].
    pub linear_skip: bool,
    /// Smallest standard deviation used to normalise a column.
    pub std_floor: f64,
}

impl Default for ImConfig {
    /// Two hidden layers of 128, tanh, residual pre-network.
    fn default() -> Self {
        ImConfig {
            hidden: vec![128, 128],
            activation: Activation::Tanh,
            residual: true,
            linear_skip: true,
            std_floor: causarm_dataset::DEFAULT_STD_FLOOR,
        }
    }
}

impl ImConfig {
    /// The same architecture with ReLU hidden units (the thesis's second variant).
    pub fn relu(self) -> Self {
        ImConfig { activation: Activation::Relu, ..self }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        check_widths("im.hidden", &self.hidden)?;
        check_floor("im.std_floor", self.std_floor)
    }
}

/// The recurrent cell of a trajectory model's decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecurrentCell {
    /// Long short-term memory (PyTorch's `nn.LSTM`).
    Lstm,
    /// Gated recurrent unit (PyTorch's `nn.GRU`).
    Gru,
}

impl RecurrentCell {
    /// The cell as Table 5.5 names it (`LSTM`, `GRU`).
    pub fn name(self) -> &'static str {
        match self {
            RecurrentCell::Lstm => "LSTM",
            RecurrentCell::Gru => "GRU",
        }
    }
}

/// The trajectory model's architecture (Fig. 4.5, as the thesis's code built it): `[s(0), s(T)]`
/// repeated at each of `steps` time steps -> `layers` stacked recurrent layers of `units` ->
/// a time-distributed dense layer of `units` (tanh) -> one head per state group (hidden layers of
/// `head` widths, tanh, then linear).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TmConfig {
    /// LSTM or GRU.
    pub cell: RecurrentCell,
    /// Stacked recurrent layers (`n_r`).
    pub layers: usize,
    /// Units of each recurrent layer and of the time-distributed dense layer (`d_r`).
    pub units: usize,
    /// Hidden widths of each head (the thesis: one layer of 20).
    pub head: Vec<usize>,
    /// Length `L` every state trajectory `s(1..T)` is edge-padded to (the thesis: 40).
    pub steps: usize,
    /// Predict each step's change from the start, `s(t) - s(0)` (angles wrapped), and add `s(0)`
    /// back, instead of `s(t)` itself: near +-pi a raw angle (the effector's rotation above all)
    /// standardises badly, its change does not.
    pub predict_delta: bool,
    /// Smallest standard deviation used to normalise a column.
    pub std_floor: f64,
    /// How [`crate::TrajectoryModel::train_aided`] forms its loss after the first epoch; the
    /// default is L_TM^(II) as Alg. 4.2 and Eq. 4.12 write it. Ignored by plain training.
    pub aided: AidedConfig,
}

/// The loss of the FM/IM-aided training from its second epoch on. The default,
/// [`AidedConfig::as_written`], is the thesis's L_TM^(II): the rectified chain
/// `s~(t) = FM[s~(t-1), IM[s~(t-1), s^'(t)]]` runs from `s(0)` over all `L` steps, and nothing else
/// is added. The other settings go beyond the thesis (see [`AidedConfig::anchored`] for the
/// measured reason).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AidedConfig {
    /// Restart the rectified chain from the plan's own state every `k` steps: at the steps
    /// `t = 1 + j k` (`j >= 1`) the IM and FM read `s^(t-1)` instead of `s~(t-1)`, so the FM rolls
    /// out at most `k` steps. `Some(1)` makes every term a one-step check of the plan's own
    /// transition, `s^(t)` against `FM[s^(t-1), IM[s^(t-1), s^'(t)]]`. `None` (as written): never.
    pub anchor_every: Option<usize>,
    /// Weight `w` of L_TM^(I) in the loss `L_TM^(II) + w L_TM^(I)` (0 as written: no ground-truth
    /// trajectory after the first epoch). Adam is nearly blind to the loss's overall scale, so
    /// only the ratio of the two terms matters.
    pub elementwise_weight: f64,
}

impl Default for AidedConfig {
    fn default() -> Self {
        Self::as_written()
    }
}

impl AidedConfig {
    /// The thesis's L_TM^(II) (Alg. 4.2, Eq. 4.12): the chain from `s(0)` over every step, alone.
    pub fn as_written() -> Self {
        AidedConfig { anchor_every: None, elementwise_weight: 0.0 }
    }

    /// Beyond the thesis: L_TM^(II) with the chain re-anchored on the plan at every step (the
    /// learned FM's multi-step drift removed: each term checks one planned transition through the
    /// IM and the FM), added to L_TM^(I) with weight 1 (the ground truth keeps the plan on the
    /// data; the FM/IM term asks that its steps be feasible).
    ///
    /// Why: with learned models the as-written chain drifts, so the truth does not minimise it (see
    /// the notes of the loss). Experiment 3's aided study (`cargo xtask experiment-3`) compares it
    /// with L_TM^(I) and the scheme as written on the same data.
    pub fn anchored() -> Self {
        AidedConfig { anchor_every: Some(1), elementwise_weight: 1.0 }
    }

    /// Whether this is the thesis's scheme as written.
    pub fn is_as_written(&self) -> bool {
        *self == Self::as_written()
    }

    /// A short name for reports: `as written`, or e.g. `anchored every 1 + 1 x L_TM^(I)`.
    pub fn name(&self) -> String {
        if self.is_as_written() {
            return "as written".to_owned();
        }
        let mut parts = Vec::new();
        match self.anchor_every {
            Some(k) => parts.push(format!("anchored every {k}")),
            None => parts.push("chain from s(0)".to_owned()),
        }
        if self.elementwise_weight != 0.0 {
            parts.push(format!("{} x L_TM^(I)", self.elementwise_weight));
        }
        parts.join(" + ")
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.anchor_every == Some(0) {
            return Err(invalid("tm.aided.anchor_every", "must be at least 1 (or absent: never)"));
        }
        if !(self.elementwise_weight.is_finite() && self.elementwise_weight >= 0.0) {
            return Err(invalid(
                "tm.aided.elementwise_weight",
                format!("must be finite and non-negative, not {}", self.elementwise_weight),
            ));
        }
        Ok(())
    }
}

impl Default for TmConfig {
    /// Table 5.5's variant #2 (LSTM, one layer of 200: the thesis's lowest overall loss), heads of
    /// 20, `L = 40`, predicting the change from `s(0)`.
    fn default() -> Self {
        TmConfig {
            cell: RecurrentCell::Lstm,
            layers: 1,
            units: 200,
            head: vec![20],
            steps: 40,
            predict_delta: true,
            std_floor: causarm_dataset::DEFAULT_STD_FLOOR,
            aided: AidedConfig::as_written(),
        }
    }
}

impl TmConfig {
    /// Table 5.5's variant `#number` (1-8: LSTM then GRU; within each, `n_r` 1, 1, 2, 2 and
    /// `d_r` 100, 200, 100, 200), otherwise the defaults; `None` for another number.
    pub fn variant(number: usize) -> Option<Self> {
        if !(1..=8).contains(&number) {
            return None;
        }
        let i = number - 1;
        Some(TmConfig {
            cell: if i < 4 { RecurrentCell::Lstm } else { RecurrentCell::Gru },
            layers: 1 + (i % 4) / 2,
            units: if i.is_multiple_of(2) { 100 } else { 200 },
            ..Self::default()
        })
    }

    /// The eight variants of Table 5.5, numbered 1-8.
    pub fn variants() -> Vec<(usize, TmConfig)> {
        (1..=8).filter_map(|n| Some((n, Self::variant(n)?))).collect()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.layers == 0 {
            return Err(invalid("tm.layers", "must be at least 1"));
        }
        if self.units == 0 {
            return Err(invalid("tm.units", "must be at least 1"));
        }
        if self.steps == 0 {
            return Err(invalid("tm.steps", "must be at least 1"));
        }
        check_widths("tm.head", &self.head)?;
        check_floor("tm.std_floor", self.std_floor)?;
        self.aided.validate()
    }
}

fn check_widths(field: &str, widths: &[usize]) -> Result<()> {
    if let Some(i) = widths.iter().position(|&w| w == 0) {
        return Err(invalid(&format!("{field}[{i}]"), "a layer needs at least one unit"));
    }
    Ok(())
}

fn check_floor(field: &str, floor: f64) -> Result<()> {
    if !(floor.is_finite() && floor > 0.0) {
        return Err(invalid(field, format!("must be positive, is {floor}")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configs_round_trip_and_validate() {
        let t = TrainConfig::default();
        t.validate().unwrap();
        let back: TrainConfig = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
        assert_eq!(back, t);
        // Partial configs take defaults; typos are rejected.
        let p: TrainConfig = serde_json::from_str(r#"{"epochs": 3, "schedule": {"kind": "constant"}}"#).unwrap();
        assert_eq!(p.epochs, 3);
        assert_eq!(p.batch_size, t.batch_size);
        assert!(serde_json::from_str::<TrainConfig>(r#"{"epoch": 3}"#).is_err());
        let bad = TrainConfig { batch_size: 0, ..t };
        assert!(bad.validate().unwrap_err().to_string().contains("train.batch_size"));
        FmConfig::thesis().validate().unwrap();
        let bad = FmConfig { trunk: vec![3, 0], ..FmConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("fm.trunk[1]"));
    }

    #[test]
    fn tm_variants_are_table_5_5() {
        let v = TmConfig::variants();
        let rows: Vec<(usize, &str, usize, usize)> =
            v.iter().map(|(n, c)| (*n, c.cell.name(), c.layers, c.units)).collect();
        assert_eq!(rows[1], (2, "LSTM", 1, 200));
        assert_eq!(rows[3], (4, "LSTM", 2, 200));
        assert_eq!(rows[4], (5, "GRU", 1, 100));
        assert_eq!(rows[7], (8, "GRU", 2, 200));
        assert!(TmConfig::variant(0).is_none() && TmConfig::variant(9).is_none());
        for (_, c) in &v {
            c.validate().unwrap();
        }
        let bad = TmConfig { steps: 0, ..TmConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("tm.steps"));
    }

    #[test]
    fn cosine_schedule_runs_from_one_to_the_final_fraction() {
        let s = LrSchedule::Cosine { final_fraction: 0.1 };
        assert!((s.factor(0, 11) - 1.0).abs() < 1e-12);
        assert!((s.factor(10, 11) - 0.1).abs() < 1e-12);
        assert!((s.factor(5, 11) - 0.55).abs() < 1e-12);
        assert_eq!(LrSchedule::Constant.factor(7, 11), 1.0);
    }
}
