//! Decoding a shard's record batches into checked [`RowBlock`]s: nulls, finite values, actions
//! and commands null together, steps and episodes in order.

use super::{PrevRow, RowBlock, ShardReader};
use crate::error::{DatasetError, Result};
use crate::schema::{EPISODE_COLUMN, STEP_COLUMN};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};

impl ShardReader {
    pub(super) fn action_on_last_row(&self, p: PrevRow) -> DatasetError {
        DatasetError::ActionMismatch {
            file: self.path.clone(),
            column: self.action_cols[0].clone(),
            row: p.row,
            episode: p.episode,
            step: p.step,
            reason: "the episode's last row has an action, so its next state is missing".into(),
        }
    }

    fn column<'a>(&self, batch: &'a RecordBatch, name: &str) -> Result<&'a dyn Array> {
        batch
            .column_by_name(name)
            .map(|a| a.as_ref())
            .ok_or_else(|| DatasetError::MissingColumn { file: self.path.clone(), column: name.to_owned() })
    }

    fn no_nulls(&self, array: &dyn Array, name: &str, first_row: u64) -> Result<()> {
        if let Some(nulls) = array.logical_nulls()
            && nulls.null_count() > 0
        {
            let i = nulls.iter().position(|valid| !valid).unwrap_or(0);
            return Err(DatasetError::UnexpectedNull {
                file: self.path.clone(),
                column: name.to_owned(),
                row: first_row + i as u64,
            });
        }
        Ok(())
    }

    pub(super) fn convert(&mut self, batch: &RecordBatch) -> Result<RowBlock> {
        let first_row = self.next_row;
        let n = batch.num_rows();
        let path = self.path.clone();
        let file = || path.clone();

        let ep_col = self.column(batch, EPISODE_COLUMN)?;
        self.no_nulls(ep_col, EPISODE_COLUMN, first_row)?;
        let episode = ep_col.as_primitive::<UInt64Type>().values().to_vec();
        let st_col = self.column(batch, STEP_COLUMN)?;
        self.no_nulls(st_col, STEP_COLUMN, first_row)?;
        let step = st_col.as_primitive::<UInt32Type>().values().to_vec();

        let non_finite = |name: &str, i: usize, value: f64| DatasetError::NonFinite {
            file: file(),
            column: name.to_owned(),
            row: first_row + i as u64,
            episode: episode[i],
            step: step[i],
            value,
        };

        let sd = self.state_cols.len();
        let mut states = vec![0.0; n * sd];
        for (c, name) in self.state_cols.iter().enumerate() {
            let array = self.column(batch, name)?;
            self.no_nulls(array, name, first_row)?;
            let values = array.as_primitive::<Float64Type>().values();
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(non_finite(name, i, values[i]));
            }
            for (i, &v) in values.iter().enumerate() {
                states[i * sd + c] = v;
            }
        }

        // The first action column decides which rows have an action; every other action and
        // command column must agree row by row.
        let first = self.column(batch, &self.action_cols[0])?;
        let has_action: Vec<bool> = (0..n).map(|i| first.is_valid(i)).collect();
        let part = |cols: &[String]| -> Result<Vec<f64>> {
            let d = cols.len();
            let mut out = vec![0.0; n * d];
            for (c, name) in cols.iter().enumerate() {
                let array = self.column(batch, name)?.as_primitive::<Float64Type>();
                for (i, &has) in has_action.iter().enumerate() {
                    if array.is_valid(i) != has {
                        return Err(DatasetError::ActionMismatch {
                            file: file(),
                            column: name.clone(),
                            row: first_row + i as u64,
                            episode: episode[i],
                            step: step[i],
                            reason: format!(
                                "is {} where `{}` is {}: a row's actions and commands are null together or not at all",
                                if has { "null" } else { "not null" },
                                self.action_cols[0],
                                if has { "not null" } else { "null" }
                            ),
                        });
                    }
                    if has {
                        let v = array.value(i);
                        if !v.is_finite() {
                            return Err(non_finite(name, i, v));
                        }
                        out[i * d + c] = v;
                    }
                }
            }
            Ok(out)
        };
        let actions = part(&self.action_cols)?;
        let commands = part(&self.command_cols)?;

        for i in 0..n {
            let row = first_row + i as u64;
            let (ep, st) = (episode[i], step[i]);
            match self.prev {
                Some(p) if p.episode == ep => {
                    if !p.has_action {
                        return Err(DatasetError::NullAction {
                            file: file(),
                            column: self.action_cols[0].clone(),
                            row: p.row,
                            episode: p.episode,
                            step: p.step,
                        });
                    }
                    let expected = p.step.saturating_add(1);
                    if st != expected {
                        return Err(DatasetError::BadStep { file: file(), row, episode: ep, expected, found: st });
                    }
                }
                prev => {
                    if let Some(p) = prev {
                        if p.has_action {
                            return Err(self.action_on_last_row(p));
                        }
                        if ep < p.episode {
                            return Err(DatasetError::BadEpisode {
                                file: file(),
                                row,
                                reason: format!(
                                    "episode {ep} follows episode {}: episodes must be contiguous and in increasing order",
                                    p.episode
                                ),
                            });
                        }
                    }
                    if st != 0 {
                        return Err(DatasetError::BadStep { file: file(), row, episode: ep, expected: 0, found: st });
                    }
                    if let Some(r) = &self.episodes
                        && !r.contains(&ep)
                    {
                        return Err(DatasetError::BadEpisode {
                            file: file(),
                            row,
                            reason: format!("episode {ep} is outside the shard's range {r:?}"),
                        });
                    }
                }
            }
            self.prev = Some(PrevRow { row, episode: ep, step: st, has_action: has_action[i] });
        }
        self.next_row += n as u64;
        Ok(RowBlock { first_row, episode, step, states, actions, commands, has_action })
    }
}
