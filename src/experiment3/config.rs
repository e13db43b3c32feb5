//! Experiment 3's model settings: the `[models]` table of its `config.toml`.

use crate::Preset;
use crate::config::common::{Config, ModelsConfig, validate_fm_im};
use crate::pipeline::ExperimentContext;
use anyhow::Result;
use anyhow::{Context as _, ensure};
use causarm_datagen::PickAndPlace;
use causarm_models::{FmConfig, ImConfig, PolicyOutput, TmConfig, TrainConfig};
use causarm_plan::{CommandMapping, ExecConfig};
use serde::{Deserialize, Serialize};

/// Experiment 3: planning (KUKA iiwa, magnet, two cubes).
pub type Exp3Config = Config<PickAndPlace, Exp3Models>;

/// Experiment 3's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp3Models {
    /// Forward model architecture (eight heads: one per state group of the layout).
    pub fm: FmConfig,
    /// Forward model training (thesis: 60 epochs of Adam 1e-3).
    pub fm_train: TrainConfig,
    /// Monolithic inverse model architecture (outputs the joint actions and a_mgt).
    pub im: ImConfig,
    /// Monolithic inverse model training (thesis: 100 epochs of AdamW 1e-3, 0.004; below the
    /// thesis preset with a cosine decay from 3e-3).
    pub im_train: TrainConfig,
    /// Cross-validation folds of the FM and the IM (of a 5-fold split by episode).
    pub folds: usize,
    /// The trajectory models of Table 5.5.
    pub tm: TmSettings,
    /// L_TM^(I) against the FM/IM-aided L_TM^(II) at several sizes of the training split.
    pub aided: AidedSettings,
    /// Plans executed in the simulator.
    pub plan: PlanSettings,
    /// The goal-conditioned policy (behaviour cloning, beyond the thesis).
    pub policy: PolicySettings,
}

/// The stages' inputs: those every experiment has, and experiment 3's config.
pub(super) type Context<'a> = ExperimentContext<'a, Exp3Config>;

/// The goal-conditioned policy `a(t) = pi(s(t), g)`: trained on the trajectory models' training
/// episodes, executed closed loop toward the held-out recorded goals and toward fresh goals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySettings {
    /// The network.
    pub net: ImConfig,
    /// Its training.
    pub train: TrainConfig,
    /// Step budget of one run (the routine's own `max_steps` by default).
    pub max_steps: usize,
    /// Fresh goals (from no recorded episode) to execute.
    pub fresh_goals: usize,
    /// What the policy gives: the layout's actions (mapped to servo commands by
    /// `models.plan.mapping`) or the servo commands themselves.
    pub output: PolicyOutput,
    /// DAgger rounds after behaviour cloning: each runs the last round's policy from every
    /// training episode's start toward its goal, has the routine label each state it visited
    /// with its own action there, and trains the next policy on all labels so far (0: plain
    /// behaviour cloning).
    pub dagger_rounds: usize,
}

/// The trajectory models (Section 4.4, Table 5.5): each variant is Table 5.5's recurrent cell,
/// `n_r` and `d_r`, with the architecture below; all train side by side on the first
/// `1 - test_share` of the episodes (by id, as the thesis's code split them) and are tested on
/// the rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TmSettings {
    /// Table 5.5's variant numbers (1-8: LSTM then GRU; `n_r` 1, 1, 2, 2; `d_r` 100, 200, 100,
    /// 200), each at most once.
    pub variants: Vec<usize>,
    /// Hidden widths of each head (the thesis's code: one layer of 20).
    pub head: Vec<usize>,
    /// `L`: every state trajectory is edge-padded to this many steps (thesis: 40). An episode
    /// longer than `L` is left out of the trajectory models' data (counted in the report).
    pub steps: usize,
    /// Heads predict `s(t) - s(0)` (angles wrapped) instead of `s(t)`.
    pub predict_delta: bool,
    /// Smallest standard deviation used to normalise a column.
    pub std_floor: f64,
    /// Training of every variant (thesis: 1,000 epochs of Adam 1e-3, batch 256).
    pub train: TrainConfig,
    /// Variants trained for another number of epochs than `train.epochs` (each variant at most
    /// once), e.g. `[[models.tm.epochs_of]]` `variant = 8`, `epochs = 400`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub epochs_of: Vec<VariantEpochs>,
    /// Share of the episodes held out for testing: the last ones by id (thesis: 0.2).
    pub test_share: f64,
}

/// A variant's own number of training epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantEpochs {
    /// Table 5.5's variant number.
    pub variant: usize,
    /// Its epochs (at least 1).
    pub epochs: usize,
}

impl TmSettings {
    /// The training of variant `number`: `train`, with the variant's own epochs from `epochs_of`.
    pub fn train_of(&self, number: usize) -> TrainConfig {
        match self.epochs_of.iter().find(|e| e.variant == number) {
            Some(e) => TrainConfig { epochs: e.epochs, ..self.train.clone() },
            None => self.train.clone(),
        }
    }

    /// The architecture of Table 5.5's variant `number`.
    pub fn variant(&self, number: usize) -> Result<TmConfig> {
        let base = TmConfig::variant(number)
            .with_context(|| format!("models.tm.variants: there is no variant #{number}; Table 5.5 has #1 to #8"))?;
        Ok(TmConfig {
            head: self.head.clone(),
            steps: self.steps,
            predict_delta: self.predict_delta,
            std_floor: self.std_floor,
            ..base
        })
    }
}

/// The FM/IM-aided loss study (Alg. 4.2, Eq. 4.12): one variant trained on L_TM^(I) and on
/// L_TM^(II) on the first `fractions` of the training episodes, through the FM and IM trained on
/// the whole training split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AidedSettings {
    /// Table 5.5's variant studied.
    pub variant: usize,
    /// Shares of the training episodes (each in (0, 1], distinct).
    pub fractions: Vec<f64>,
    /// Training of both losses (the same epochs, optimiser and seed).
    pub train: TrainConfig,
}

/// Plans executed in the simulator from the test episodes' recorded starts toward their
/// recorded goals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSettings {
    /// Test episodes executed (evenly spaced over the test split; all of them if fewer).
    pub episodes: usize,
    /// The closed loop's third mode replans from the observed state every this many steps.
    pub replan_every: usize,
    /// Action to servo command.
    pub mapping: CommandMapping,
    /// Test episodes whose planned and executed paths are drawn.
    pub figure_episodes: usize,
}

impl Exp3Models {
    /// The settings of a preset. `thesis`: the thesis's 60 FM epochs (Adam 1e-3), 100 IM epochs
    /// (AdamW 1e-3, 0.004) and 1,000 epochs of each trajectory model (Adam 1e-3, batch 256), the
    /// aided study on the thesis's best variant (#2) at 1,000 epochs, every test episode
    /// executed. Below it this crate's recipe for FM and IM (Adam, or the thesis's AdamW for the
    /// IM, from 3e-3 with a cosine decay, batches of 256), the trajectory models on batches of 64.
    /// `quick` (1,000 episodes): FM 40 epochs, IM 1,000 (about the thesis's number of updates, 100
    /// epochs of 12 times the data), all eight variants and the aided study 40 epochs, every test episode
    /// executed. `smoke` (10 episodes): variants #1 and #5 only, a few epochs.
    pub fn for_preset(preset: Preset) -> Self {
        let size = |smoke: usize, quick: usize, thesis: usize| preset.pick(smoke, quick, thesis);
        let (fm_train, im_train) = match preset {
            Preset::Thesis => {
                (TrainConfig::thesis_fm(), TrainConfig { epochs: 100, ..TrainConfig::thesis_im_monolithic() })
            }
            _ => (
                TrainConfig { epochs: size(20, 40, 0), ..TrainConfig::default() },
                TrainConfig { epochs: size(2, 1000, 0), ..TrainConfig::inverse_model() },
            ),
        };
        let base = TmConfig::default();
        // The thesis's Adam 1e-3; below its scale batches of 64 (the thesis's 256 leave 800
        // episodes 4 steps an epoch).
        let tm_train =
            TrainConfig { epochs: size(3, 40, 1000), batch_size: size(64, 64, 256), ..TrainConfig::thesis_tm() };
        Exp3Models {
            fm: FmConfig::default(),
            fm_train,
            im: ImConfig::default(),
            im_train,
            folds: 5,
            tm: TmSettings {
                // Smoke: one LSTM and one GRU, the smallest; the others train the eight.
                variants: if preset == Preset::Smoke { vec![1, 5] } else { (1..=8).collect() },
                head: base.head,
                steps: base.steps,
                predict_delta: base.predict_delta,
                std_floor: base.std_floor,
                train: tm_train.clone(),
                epochs_of: Vec::new(),
                test_share: 0.2,
            },
            aided: AidedSettings {
                variant: if preset == Preset::Smoke { 1 } else { 2 },
                fractions: if preset == Preset::Smoke { vec![1.0, 0.5] } else { vec![1.0, 0.3, 0.1] },
                train: tm_train,
            },
            policy: PolicySettings {
                net: ImConfig { hidden: vec![256, 256], ..ImConfig::default() },
                train: TrainConfig { epochs: size(5, 300, 300), batch_size: 256, ..TrainConfig::inverse_model() },
                max_steps: 60,
                fresh_goals: size(2, 100, 200),
                output: PolicyOutput::Effector,
                dagger_rounds: size(1, 3, 3),
            },
            plan: PlanSettings {
                episodes: size(2, 200, 2400),
                replan_every: 10,
                // The executor's default: on test episodes 800..1000 of seed 0 the recorded states
                // with exact actions place 196/200 closed loop with 2 Newton steps or 6, but open
                // loop 154 with 2 and 184 with 6 (`oracle_rates` example of causarm-plan).
                mapping: ExecConfig::default().mapping,
                figure_episodes: size(1, 3, 3),
            },
        }
    }
}

impl Default for Exp3Models {
    /// The `quick` preset's settings.
    fn default() -> Self {
        Exp3Models::for_preset(Preset::Quick)
    }
}

impl ModelsConfig for Exp3Models {
    fn validate(&self) -> Result<()> {
        validate_fm_im(self.folds, &self.fm, &self.fm_train, &self.im, &self.im_train)?;
        let tm = &self.tm;
        ensure!(!tm.variants.is_empty(), "models.tm.variants must name at least one of Table 5.5's variants #1 to #8");
        for (i, &v) in tm.variants.iter().enumerate() {
            ensure!(!tm.variants[..i].contains(&v), "models.tm.variants names variant #{v} twice");
            tm.variant(v)?.validate().context("in models.tm")?;
        }
        tm.train.validate().context("in models.tm.train")?;
        for (i, e) in tm.epochs_of.iter().enumerate() {
            ensure!(
                tm.variants.contains(&e.variant),
                "models.tm.epochs_of names variant #{}, which models.tm.variants does not train",
                e.variant
            );
            ensure!(
                !tm.epochs_of[..i].iter().any(|o| o.variant == e.variant),
                "models.tm.epochs_of names variant #{} twice",
                e.variant
            );
            ensure!(e.epochs >= 1, "models.tm.epochs_of: variant #{} must train at least 1 epoch", e.variant);
        }
        // The trajectory models watch the test split after each epoch (the report's test curves):
        // stopping on it would choose the weights by the test data.
        for (key, train) in [("models.tm.train", &tm.train), ("models.aided.train", &self.aided.train)] {
            ensure!(
                train.early_stopping.is_none(),
                "{key}.early_stopping: experiment 3's trajectory models watch the test split after every epoch, \
                 and stopping on it would choose their weights by the test data; remove the key (early stopping \
                 on a validation split is `TrajectoryModel::train_watched` with `TrainConfig::early_stopping`)"
            );
        }
        ensure!(
            tm.test_share.is_finite() && tm.test_share > 0.0 && tm.test_share < 1.0,
            "models.tm.test_share must be in (0, 1), is {}",
            tm.test_share
        );
        let a = &self.aided;
        tm.variant(a.variant).context("in models.aided.variant")?;
        ensure!(!a.fractions.is_empty(), "models.aided.fractions must hold at least one share");
        for (i, &f) in a.fractions.iter().enumerate() {
            ensure!(f.is_finite() && f > 0.0 && f <= 1.0, "models.aided.fractions[{i}] must be in (0, 1], is {f}");
            ensure!(!a.fractions[..i].contains(&f), "models.aided.fractions holds {f} twice");
        }
        a.train.validate().context("in models.aided.train")?;
        let pol = &self.policy;
        pol.net.validate().context("in models.policy.net")?;
        pol.train.validate().context("in models.policy.train")?;
        ensure!(pol.max_steps >= 1, "models.policy.max_steps must be at least 1");
        let p = &self.plan;
        ensure!(p.episodes >= 1, "models.plan.episodes must be at least 1");
        ensure!(p.replan_every >= 1, "models.plan.replan_every must be at least 1");
        let exec = ExecConfig { mapping: p.mapping, max_steps: tm.steps, ..ExecConfig::default() };
        exec.validate().context("in models.plan")?;
        ensure!(
            p.figure_episodes <= p.episodes,
            "models.plan.figure_episodes must be at most models.plan.episodes ({}), is {}",
            p.episodes,
            p.figure_episodes
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use causarm_models::EarlyStopping;

    #[test]
    fn a_variant_trains_its_own_epochs_and_stopping_on_the_test_split_is_refused() {
        let mut m = Exp3Models::for_preset(Preset::Quick);
        m.tm.epochs_of = vec![VariantEpochs { variant: 8, epochs: 400 }];
        m.validate().unwrap();
        assert_eq!(m.tm.train_of(8).epochs, 400);
        assert_eq!(m.tm.train_of(7), m.tm.train);
        let refused = |m: &Exp3Models, words: &str| {
            let e = format!("{:#}", m.validate().unwrap_err());
            assert!(e.contains(words), "{e}");
        };
        let mut twice = m.clone();
        twice.tm.epochs_of.push(VariantEpochs { variant: 8, epochs: 10 });
        refused(&twice, "names variant #8 twice");
        let mut untrained = m.clone();
        untrained.tm.variants = vec![1, 2];
        refused(&untrained, "models.tm.epochs_of names variant #8");
        let mut stopping = m.clone();
        stopping.aided.train.early_stopping = Some(EarlyStopping { patience: 5 });
        refused(&stopping, "models.aided.train.early_stopping");
    }
}
