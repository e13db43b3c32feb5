//! The learned models of causarm, in Burn: the arm's forward model (what an action does), its
//! inverse models (which action gets from one state to the next), mental simulation (the forward
//! model chained on its own predictions), cross-validation, checkpoints and exports.
//!
//! Data come in as [`causarm_dataset::Transitions`] (`s(t)`, `a(t)`, `s(t+1)` with their
//! [`causarm_layout::Layout`]); every model keeps the layout it was trained on and refuses data or
//! checkpoints of another.
//!
//! # Main types
//! * [`ForwardModel`]: `[s(t), a(t)] -> s(t+1)`, a shared trunk and one head per state group, trained
//!   on Eq. 4.2 (the mean of the heads' MSE on normalised targets). By default each head predicts the
//!   normalised change `s(t+1) - s(t)` (angles wrapped) and `s(t)` is added back
//!   ([`FmConfig::predict_delta`]).
//! * [`InverseModel`] of an [`ImKind`]: monolithic `[s(t), s'(t+1)] -> a(t)`, base
//!   `[s(t), s(t+1)] -> a(t)`, pre-network `[s(t), s'(t+1)] -> theta(t+1)`; [`ImAssembly`] chains the
//!   last two, and [`ThetaSource`] gives the thesis's baselines (`theta(t+1) = 0`, sampled).
//! * [`TrajectoryModel`]: `[s(0), s(T)] -> s(1..L)` (Eq. 4.7), the thesis's decoder (the inputs
//!   repeated at every step, a fused LSTM or GRU stack of [`TmConfig`], a time-distributed dense
//!   layer and one head per state group) on [`TrajectorySet`]s (episodes edge-padded to `L`, see
//!   [`edge_pad`]); trained on L_TM^(I) (Eq. 4.11, [`TrajectoryModel::train`]) or on the
//!   FM/IM-aided L_TM^(II) (Alg. 4.2, Eq. 4.12, [`TrajectoryModel::train_aided`]); errors per head
//!   over padded and true steps ([`TmMetrics`]); checkpoints of network kind `recurrent`.
//! * [`TrainConfig`] (Adam/AdamW, learning rate, weight decay, epochs, batch, schedule, seed),
//!   [`FmConfig`], [`ImConfig`]: plain serde structs. Training is seeded: the same seed gives the same
//!   weights, whatever the number of threads. A `&dyn Fn(epoch, loss)` reports progress.
//! * [`Model`]: what both are ([`ForwardModel`] = `Model<FmConfig>`, [`InverseModel`] =
//!   `Model<ImSpec>`): the layout, the spec, the training config and the network with its
//!   normalisation; accessors, checkpoints and exports are written once there.
//! * [`cross_validate`] runs a closure per [`FoldSplit`] fold (seeds from [`fold_seed`]);
//!   [`CvReport`] summarises per-fold [`Metrics`]; [`mental_simulation`] gives `E(k)` per head
//!   (Eq. 5.2); [`Metrics`] are in physical units, looked up by group name
//!   ([`causarm_layout::groups`]): a missing group is [`ModelError::NoSuchGroup`], never NaN.
//! * [`run_jobs`] trains independent models (folds, variants) side by side, one thread each;
//!   [`cross_validate`] uses it with [`cpu_threads`] workers.
//! * One training core (the crate-private `trainer` module) under every model: normalisation,
//!   batches gathered by index from host buffers (rows `[features]` or sequences
//!   `[steps, features]`), the optimiser built from [`TrainConfig`], the learning-rate schedule,
//!   the epoch loop with its divergence check ([`ModelError::Diverged`]), progress and the seeded
//!   generator; a network plugs in by giving the loss of a batch. [`TrainReport`] is its record.
//! * Checkpoints ([`Model::save`], [`Model::load`]): one file holding weights, config,
//!   layout and normalisation, written atomically. [`Model::export_safetensors`] writes the
//!   weights with PyTorch's names; [`Model::export_dense_chain`] gives a
//!   [`DenseChainExport`], plain `Vec<f32>` layers for crates that must not depend on Burn.
//! * The backend is a run-time [`Device`] (Burn 0.22): [`default_device`] is Burn's `flex` CPU
//!   backend; [`BackendKind`] names the ones compiled in (`ndarray` and `wgpu` features).
//! * [`ModelError`]: the one error type.
//!
//! # Design choices
//! * **Targets.** Inputs `[s(t), a(t)]` are standardised with the training data's mean and
//!   standard deviation (floored at [`FmConfig::std_floor`], so a constant column is only
//!   centred). Each head's target is its group's change `s(t+1) - s(t)` (angles: the wrapped
//!   change), standardised per column; the loss is Eq. 4.2 on those. Predictions are `s(t)` plus
//!   the de-standardised change, angles wrapped to [-pi, pi]; [`Metrics`] are in physical units (m,
//!   rad on wrapped differences). [`FmConfig::thesis`] predicts `s(t+1)` itself, as the thesis did.
//! * **Linear bypass.** Each head adds a learned linear map of the inputs to its MLP output
//!   ([`FmConfig::linear_skip`]). On experiment 1 the joint change is the action itself, which
//!   saturating tanh units only approximate; the bypass carries it exactly and the MLP is left to
//!   learn the kinematics of the effector.
//! * **Sizes.** Default FM: `[s, a]` -> 128 -> 128 -> heads of 64 -> group, tanh; Adam at 3e-3 with
//!   a cosine decay to 1 % over 200 epochs of batch 256. Inverse models: 128 -> 128, tanh or
//!   ReLU, the same bypass; the same schedule serves them too, with the thesis's AdamW
//!   ([`TrainConfig::inverse_model`]). What these recipes reach on each experiment's data, beside
//!   the thesis's figures, is in the experiments' reports (`cargo xtask experiment-N`).
//! * **Initialisation and determinism.** Weights are Glorot-uniform with zero biases (Keras's
//!   defaults, as the thesis's models had), drawn from a ChaCha8 generator seeded by
//!   [`TrainConfig::seed`], which also shuffles the batches; Burn's global generator is never
//!   used. The dense layers' products run on the crate's own blocked kernel (AVX-512 where the
//!   CPU has it, a portable path elsewhere; forward and backward as one custom operation), which
//!   splits a product over threads only from 64M multiply-adds and never reorders a sum, so the
//!   weights do not depend on the thread count (a test trains with one and two threads). Its two
//!   paths round alike (fused multiply-adds in one order), and each head's MSE is summed in one
//!   order on every CPU, so weights and losses do not depend on the CPU either (the pinned
//!   fingerprints hold on x86-64 with or without AVX-512).
//! * **Parallelism.** At these sizes a training runs as fast on one thread as on two (the
//!   products are too small to split well), so [`run_jobs`] runs whole trainings side by side
//!   instead, each in its own one-thread rayon pool: two FM trainings at once give 1.88x the
//!   samples/s of one (`cargo xtask bench train`). Results come back in job order and do not
//!   depend on the worker count (a test).
//! * **Checkpoints.** One file: magic `CAUSARM1`, a JSON header (format [`CHECKPOINT_FORMAT`],
//!   model kind, layout, config, training config, normalisation, and the network as
//!   `{"kind": "dense", ...shape}`: a [`NetworkKind`], so a recurrent model fits beside the dense
//!   ones, and `weights_sha256`), then the weights as a burnpack buffer; written through
//!   [`causarm_layout::atomic`] (temporary file, fsync, rename, directory fsync). Loading refuses
//!   another model kind, network kind or format, naming both; [`Model::load_for`] also another
//!   layout. Every load checks the weights against their SHA-256: a checkpoint damaged in place,
//!   or one of an older format without the digest, is an error naming the file and saying to
//!   delete it and rerun the stage that wrote it.
//! * **PyTorch.** [`Model::export_safetensors`] writes burn-store's SafeTensors with its
//!   PyTorch adapter: `trunk.{i}.weight` `[out, in]` and `.bias`, `heads.{h}.layers.{j}.weight` and
//!   `.bias`, `heads.{h}.skip.weight` (the bypass, no bias), the checkpoint header as JSON under
//!   the metadata key `causarm.header`. The matching `torch.nn` module has `trunk` and `heads` as
//!   `ModuleList`s of `Linear` (each head a module with `layers: ModuleList` and `skip: Linear`
//!   without bias); the activation follows every trunk layer and every head layer but the last;
//!   a head's output is `layers(trunk(x_n)) + skip(x_n)` on standardised inputs `x_n`.
//!
//! ```
//! use causarm_dataset::{Matrix, Transitions};
//! use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS};
//! use causarm_layout::{FeatureKind, Group, Layout};
//! use causarm_models::{FmConfig, ForwardModel, TrainConfig, default_device};
//!
//! // A toy world: a 2-D effector moved by half of a 2-D action.
//! let layout = Layout {
//!     state: vec![Group::suffixed(EFFECTOR_POSITION, "ef_", &["x", "y"], FeatureKind::Position, "m")],
//!     action: vec![Group::indexed(JOINTS, "a_", 2, FeatureKind::Joint, "rad")],
//!     command: vec![],
//! };
//! let n = 256;
//! let s: Vec<f32> = (0..2 * n).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect();
//! let a: Vec<f32> = (0..2 * n).map(|i| ((i * 53 % 89) as f32 / 44.0) - 1.0).collect();
//! let next: Vec<f32> = s.iter().zip(&a).map(|(s, a)| s + 0.5 * a).collect();
//! let data = Transitions {
//!     layout,
//!     states: Matrix::new(n, 2, s)?,
//!     actions: Matrix::new(n, 2, a)?,
//!     next_states: Matrix::new(n, 2, next)?,
//!     episode: vec![0; n],
//!     step: (0..n as u32).collect(),
//! };
//!
//! let config = FmConfig { trunk: vec![16], head: vec![], ..FmConfig::default() };
//! let train = TrainConfig { epochs: 30, batch_size: 32, ..TrainConfig::default() };
//! let (fm, report) = ForwardModel::train(&data, &config, &train, &default_device(), &|_epoch, _loss| {})?;
//! assert!(report.final_loss() < report.epoch_losses[0]);
//! let metrics = fm.evaluate(&data)?;
//! assert!(metrics.try_mae(EFFECTOR_POSITION)? < 0.05); // metres
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

mod backend;
// Issue 11: fused tanh and recurrent layers (own files).
pub mod activation;
mod checkpoint;
mod config;
mod cv;
mod error;
mod export;
mod fm;
mod im;
mod kernels;
mod mental;
mod metrics;
mod model;
mod net;
mod policy;
mod recurrent;
mod regressor;
mod tm;
mod trainer;

pub use backend::{BackendKind, Device, cpu_threads, default_device, with_threads};
pub use checkpoint::{CHECKPOINT_FORMAT, ModelKind, NetworkKind};
pub use config::{
    Activation, AidedConfig, FmConfig, ImConfig, LrSchedule, OptimizerConfig, OptimizerKind, RecurrentCell, TmConfig,
    TrainConfig,
};
pub use cv::{CvReport, FoldSplit, GroupSummary, cross_validate, fold_data, fold_seed, run_jobs};
pub use error::{ModelError, Result};
pub use export::{DenseChainExport, DenseLayerExport};
pub use fm::ForwardModel;
pub use im::{ImAssembly, ImKind, ImSpec, InverseModel, ThetaSource};
pub use mental::{MentalSimHead, MentalSimReport, mental_simulation};
pub use metrics::{GroupError, Metrics};
pub use model::{Model, ModelSpec};
pub use policy::{EFFECTOR_OUTPUTS, Policy, PolicyData, PolicyOutput, PolicySpec};
pub use tm::{TmMetrics, TrajectoryModel, TrajectorySet, edge_pad};
pub use trainer::{EarlyStopping, TrainReport};
// Issue 11: fused recurrent layers.
pub use recurrent::{
    Gru, Lstm, LstmState, NamedTensor, RecurrentConfig, RecurrentLayer, RecurrentPath, write_safetensors,
};
