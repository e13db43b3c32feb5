//! Watching a training on data it never trains on: the loss there after every epoch, and early
//! stopping on it.

use super::{Batcher, Objective};
use crate::error::{ModelError, Result};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Early stopping ([`TrainConfig::early_stopping`](crate::TrainConfig::early_stopping)): training
/// stops once the loss on the watched data has not fallen below its lowest for `patience` epochs,
/// and the weights of the epoch of that lowest loss are kept. The watched data must be none of
/// the data the model is tested on: a validation split of the training data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EarlyStopping {
    /// Epochs without a new lowest watched loss after which training stops (at least 1).
    pub patience: usize,
}

/// The watched data of one training, its loss after each epoch and the best epoch so far.
pub(super) struct Watch<'a, M, B> {
    stopping: Option<EarlyStopping>,
    data: Option<&'a B>,
    batch: usize,
    losses: Vec<f64>,
    /// The epoch of the lowest watched loss, that loss and (with early stopping) its weights.
    best: Option<(usize, f64, Option<M>)>,
}

impl<'a, M: Objective, B: Batcher<Batch = M::Batch>> Watch<'a, M, B> {
    /// Watches `data` (if any) in batches of `batch`; early stopping needs data to watch.
    pub(super) fn new(stopping: Option<EarlyStopping>, data: Option<&'a B>, batch: usize) -> Result<Self> {
        if stopping.is_some() && data.is_none_or(|d| d.len() == 0) {
            return Err(ModelError::InvalidConfig {
                field: "train.early_stopping".into(),
                reason: "needs watched data to stop on (a validation split of the training data); none was given"
                    .into(),
            });
        }
        let data = data.filter(|d| d.len() > 0);
        Ok(Watch { stopping, data, batch: batch.max(1), losses: Vec::new(), best: None })
    }

    /// Measures the watched loss after `epoch`; whether training should stop.
    pub(super) fn after_epoch(&mut self, model: &M, epoch: usize, device: &Device) -> bool {
        let Some(data) = self.data else { return false };
        let loss = mean_loss(model, data, self.batch, device);
        self.losses.push(loss);
        let better = self.best.as_ref().is_none_or(|(_, lowest, _)| loss < *lowest);
        if better {
            self.best = Some((epoch, loss, self.stopping.map(|_| model.clone())));
        }
        match (self.stopping, &self.best) {
            (Some(s), Some((best, _, _))) => epoch - best >= s.patience,
            _ => false,
        }
    }

    /// The model to return (the best epoch's with early stopping, else `last`), the watched
    /// losses and, with early stopping, the best epoch.
    pub(super) fn finish(self, last: M) -> (M, Vec<f64>, Option<usize>) {
        match (self.stopping, self.best) {
            (Some(_), Some((epoch, _, Some(model)))) => (model, self.losses, Some(epoch)),
            _ => (last, self.losses, None),
        }
    }
}

/// The sample-weighted mean of [`Objective::monitor`] over `data` in order, without gradients.
fn mean_loss<M: Objective, B: Batcher<Batch = M::Batch>>(model: &M, data: &B, batch: usize, device: &Device) -> f64 {
    let model = model.clone().no_grad();
    let n = data.len();
    let rows: Vec<usize> = (0..n).collect();
    let mut sum: Option<Tensor<1>> = None;
    for chunk in rows.chunks(batch) {
        let weighted = model.monitor(data.batch(chunk, device)).mul_scalar(chunk.len() as f32);
        sum = Some(match sum {
            None => weighted,
            Some(s) => s + weighted,
        });
    }
    sum.expect("watched data are not empty").into_scalar::<f32>() as f64 / n as f64
}
