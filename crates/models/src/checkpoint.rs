//! Checkpoints: one self-describing file per model, written atomically.
//!
//! Format (version 1): the 8 bytes `CAUSARM1`, a little-endian `u64` header length, the header as
//! JSON ([`Header`]: model kind, crate version, layout, config, training config, normalisation and
//! the network's shape), then the weights as a burnpack buffer (Burn's own format, from
//! `ModuleRecord::into_bytes`). The file is written as `<path>.tmp`, synced, and renamed over
//! `<path>`, so a reader never sees a partial checkpoint.

use crate::config::TrainConfig;
use crate::error::{ModelError, Result, io};
use crate::regressor::{Regressor, RegressorMeta};
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use causarm_layout::Layout;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"CAUSARM1";
/// The checkpoint format version this crate writes and reads.
pub const CHECKPOINT_FORMAT: u32 = 1;

/// What a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// A [`crate::ForwardModel`].
    ForwardModel,
    /// A [`crate::InverseModel`] (its [`crate::ImKind`] is in the config).
    InverseModel,
}

impl ModelKind {
    fn name(self) -> &'static str {
        match self {
            ModelKind::ForwardModel => "forward_model",
            ModelKind::InverseModel => "inverse_model",
        }
    }
}

/// The JSON header of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Header {
    pub(crate) format: u32,
    pub(crate) kind: ModelKind,
    pub(crate) crate_version: String,
    pub(crate) layout: Layout,
    /// The model's own config (`FmConfig`, or `{kind, config}` for an inverse model).
    pub(crate) config: serde_json::Value,
    pub(crate) train: Option<TrainConfig>,
    pub(crate) regressor: RegressorMeta,
}

impl Header {
    pub(crate) fn new(
        kind: ModelKind,
        layout: &Layout,
        config: serde_json::Value,
        train: Option<TrainConfig>,
        reg: &Regressor,
    ) -> Self {
        Header {
            format: CHECKPOINT_FORMAT,
            kind,
            crate_version: env!("CARGO_PKG_VERSION").to_owned(),
            layout: layout.clone(),
            config,
            train,
            regressor: reg.meta.clone(),
        }
    }
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` through a synced temporary file and a rename.
pub(crate) fn write_atomic(path: &Path, write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let tmp = tmp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        write(&mut f)?;
        f.sync_all()
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&tmp)(e));
    }
    std::fs::rename(&tmp, path).map_err(io(path))?;
    Ok(())
}

pub(crate) fn write(path: &Path, header: &Header, reg: &Regressor) -> Result<()> {
    let json = serde_json::to_vec(header).expect("a header always serialises");
    let weights = reg.net.clone().into_record().into_bytes().map_err(|e| ModelError::Weights(format!("{e:?}")))?;
    write_atomic(path, |f| {
        f.write_all(MAGIC)?;
        f.write_all(&(json.len() as u64).to_le_bytes())?;
        f.write_all(&json)?;
        f.write_all(&weights)
    })?;
    tracing::info!(path = %path.display(), kind = header.kind.name(), "checkpoint written");
    Ok(())
}

pub(crate) fn read(path: &Path, expected: ModelKind, device: &Device) -> Result<(Header, Regressor)> {
    let bad = |reason: String| ModelError::BadCheckpoint { path: path.to_owned(), reason };
    let bytes = std::fs::read(path).map_err(io(path))?;
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad("it does not start with the causarm checkpoint magic `CAUSARM1`".into()));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    let json = bytes
        .get(16..16usize.saturating_add(len))
        .ok_or_else(|| bad(format!("the header claims {len} bytes; the file is shorter")))?;
    let header: Header = serde_json::from_slice(json).map_err(|e| bad(format!("header: {e}")))?;
    if header.format != CHECKPOINT_FORMAT {
        return Err(bad(format!("format {} (this crate reads {CHECKPOINT_FORMAT})", header.format)));
    }
    if header.kind != expected {
        return Err(ModelError::WrongKind {
            path: path.to_owned(),
            expected: expected.name().into(),
            found: header.kind.name().into(),
        });
    }
    header.layout.validate().map_err(|e| bad(format!("layout: {e}")))?;
    let weights = Bytes::from_bytes_vec(bytes[16 + len..].to_vec());
    let record = ModuleRecord::from_bytes(weights).map_err(|e| bad(format!("weights: {e:?}")))?;
    let net = header
        .regressor
        .shape()
        .zeros(device)
        .try_load_record(record)
        .map_err(|e| bad(format!("weights do not fit the network: {e:?}")))?;
    let reg = Regressor::from_parts(header.regressor.clone(), net, device.clone());
    tracing::info!(path = %path.display(), kind = header.kind.name(), "checkpoint loaded");
    Ok((header, reg))
}

/// SafeTensors with PyTorch's names and `[out, in]` weights (burn-store's `BurnToPyTorchAdapter`),
/// the header JSON under the metadata key `causarm.header`.
/// The same safetensors file with its JSON header's keys sorted (burn-store writes them in hash
/// order, so the same weights would give other bytes each time) and padded with spaces to a
/// multiple of 8 bytes, as the format recommends. Tensor offsets count from the end of the
/// header, so they stay valid.
fn canonical_safetensors(bytes: &[u8]) -> Result<Vec<u8>> {
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(map) => {
                let mut entries: Vec<_> = map.into_iter().collect();
                entries.sort_by(|a, b| a.0.cmp(&b.0));
                serde_json::Value::Object(entries.into_iter().map(|(k, v)| (k, sorted(v))).collect())
            }
            serde_json::Value::Array(items) => serde_json::Value::Array(items.into_iter().map(sorted).collect()),
            other => other,
        }
    }
    let bad = |why: &str| ModelError::Weights(format!("burn-store wrote an unreadable safetensors file: {why}"));
    let len = bytes.get(..8).ok_or_else(|| bad("shorter than its length prefix"))?;
    let len = u64::from_le_bytes(len.try_into().expect("8 bytes")) as usize;
    let header = bytes.get(8..8 + len).ok_or_else(|| bad("shorter than its header"))?;
    let header: serde_json::Value = serde_json::from_slice(header).map_err(|e| bad(&e.to_string()))?;
    let mut text = serde_json::to_vec(&sorted(header)).expect("a JSON value serialises");
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - len);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + len..]);
    Ok(out)
}

pub(crate) fn export_safetensors(path: &Path, header: &Header, reg: &Regressor) -> Result<()> {
    use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};
    let json = serde_json::to_string(header).expect("a header always serialises");
    let mut store =
        SafetensorsStore::from_bytes(None).with_to_adapter(BurnToPyTorchAdapter).metadata("causarm.header", json);
    reg.net.save_into(&mut store).map_err(|e| ModelError::Weights(format!("safetensors: {e:?}")))?;
    let bytes = store.get_bytes().map_err(|e| ModelError::Weights(format!("safetensors: {e:?}")))?;
    let bytes = canonical_safetensors(&bytes)?;
    write_atomic(path, |f| f.write_all(&bytes))?;
    tracing::info!(path = %path.display(), "safetensors written");
    Ok(())
}
