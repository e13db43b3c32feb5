//! One training job's files: its checkpoint and its record, the record written last.

use super::{load_json, load_model, redo_hint, save_json};
use anyhow::{Context, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// One training job of a run: a model saved as `<dir>/<name>.ckpt` and its record (what training
/// reported) as `<dir>/<name>.json`. The record is written last, after the checkpoint, so it marks
/// the job done: a job is done when its record and its checkpoint are both there
/// ([`Job::is_done`]); [`Job::run`] reuses a done job, trains one that is not (an interrupted
/// job leaves at most a checkpoint, which is overwritten), and refuses, naming the file, one
/// whose record or checkpoint is present but unusable. Stages that train several jobs side by
/// side use the parts: [`Job::is_done`] to choose, [`Job::finish`] in each worker, [`Job::load`]
/// after. A job is thus what a scheduler outside the process can run, one at a time, idempotently.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    /// The job's name (the stem of its files).
    pub name: String,
    /// `<dir>/<name>.ckpt`.
    pub checkpoint: PathBuf,
    /// `<dir>/<name>.json`.
    pub record: PathBuf,
}

impl Job {
    /// The job `name` with its files in `dir`.
    pub fn new(dir: &Path, name: &str) -> Self {
        Job {
            name: name.to_owned(),
            checkpoint: dir.join(format!("{name}.ckpt")),
            record: dir.join(format!("{name}.json")),
        }
    }

    /// Whether the job is done: its record and its checkpoint both exist (a checkpoint without
    /// a record is an interrupted job; a record without a checkpoint, a lost model: both train
    /// again).
    pub fn is_done(&self) -> bool {
        self.record.exists() && self.checkpoint.exists()
    }

    /// A path beside the checkpoint with another extension (e.g. the `.safetensors` export).
    pub fn beside(&self, extension: &str) -> PathBuf {
        self.checkpoint.with_extension(extension)
    }

    /// Ends a job: `save` writes the trained model to the checkpoint path, then the record is
    /// written (atomically), which marks the job done. Returns the record.
    pub fn finish<R: Serialize>(&self, save: impl FnOnce(&Path) -> Result<()>, record: R) -> Result<R> {
        save(&self.checkpoint)?;
        save_json(&self.record, record)
    }

    /// The model and record of a done job; an error naming the file when either is missing or
    /// unusable, and saying how to redo the job.
    pub fn load<M, R, E>(&self, load: impl FnOnce(&Path) -> Result<M, E>) -> Result<(M, R)>
    where
        R: DeserializeOwned,
        E: std::error::Error + Send + Sync + 'static,
    {
        let missing =
            |path: &Path| format!("job {}: {} is missing; {}", self.name, path.display(), redo_hint(&self.record));
        let record = load_json::<R>(&self.record)?.with_context(|| missing(&self.record))?;
        let model = load_model(&self.checkpoint, load)?.with_context(|| missing(&self.checkpoint))?;
        Ok((model, record))
    }

    /// The job's model and record: loaded by `load` when the job is done, else made by `train`,
    /// saved by `save` to the checkpoint path, and its record written.
    pub fn run<M, R, E>(
        &self,
        load: impl FnOnce(&Path) -> Result<M, E>,
        train: impl FnOnce() -> Result<(M, R)>,
        save: impl FnOnce(&M, &Path) -> Result<()>,
    ) -> Result<(M, R)>
    where
        R: Serialize + DeserializeOwned,
        E: std::error::Error + Send + Sync + 'static,
    {
        if self.is_done() {
            return self.load(load);
        }
        let (model, record) = train()?;
        let record = self.finish(|path| save(&model, path), record)?;
        Ok((model, record))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new().prefix(&format!("causarm-pipeline-{name}-")).tempdir().unwrap()
    }

    #[test]
    fn a_job_is_done_by_its_record_and_checkpoint_and_reused_or_redone() {
        let d = dir("job");
        let job = Job::new(d.path(), "fm-fold0");
        assert_eq!(
            (job.checkpoint.file_name().unwrap(), job.beside("safetensors").file_name().unwrap()),
            ("fm-fold0.ckpt".as_ref(), "fm-fold0.safetensors".as_ref())
        );
        let load = |p: &Path| std::fs::read_to_string(p);
        let save = |m: &String, p: &Path| Ok(std::fs::write(p, m)?);
        // Not done: trained, the checkpoint written before the record.
        assert!(!job.is_done());
        let (m, r) = job.run(load, || Ok(("weights".to_owned(), 7u32)), save).unwrap();
        assert_eq!((m.as_str(), r), ("weights", 7));
        assert!(job.is_done());
        assert!(
            std::fs::metadata(&job.checkpoint).unwrap().modified().unwrap()
                <= std::fs::metadata(&job.record).unwrap().modified().unwrap()
        );
        // Done: reused, never trained again.
        let (m, r): (String, u32) = job.run(load, || panic!("a done job is not retrained"), save).unwrap();
        assert_eq!((m.as_str(), r), ("weights", 7));
        // A lost model makes the job not done, and it trains again.
        std::fs::remove_file(&job.checkpoint).unwrap();
        assert!(!job.is_done());
        let err = format!("{:#}", job.load::<String, u32, _>(load).unwrap_err());
        assert!(err.contains("fm-fold0.ckpt is missing") && err.contains("fm-fold0.json"), "{err}");
        let (_, r) = job.run(load, || Ok(("again".to_owned(), 8u32)), save).unwrap();
        assert_eq!(r, 8);
        // An interrupted job (a checkpoint, no record) is not done either.
        std::fs::remove_file(&job.record).unwrap();
        assert!(!job.is_done());
        // A damaged record is refused by name, not overwritten.
        std::fs::write(&job.record, "{ half").unwrap();
        let err = format!("{:#}", job.load::<String, u32, _>(load).unwrap_err());
        assert!(err.contains("fm-fold0.json"), "{err}");
    }
}
