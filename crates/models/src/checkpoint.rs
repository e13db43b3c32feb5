//! Checkpoints: one self-describing file per model, written atomically.
//!
//! Format (version 3): the 8 bytes `CAUSARM1`, a little-endian `u64` header length, the header as
//! JSON ([`Header`]: model kind, crate version, layout, config, training config, the regressor's
//! normalisation and heads, and the network: `{"kind": "dense", ...}` with its shape; beside them
//! `weights_sha256`, the SHA-256 of the weights in lower-case hex), then the weights as a
//! burnpack buffer (Burn's own format, from `ModuleRecord::into_bytes`). The file is written
//! through [`causarm_layout::atomic`] (a synced temporary file renamed over the target, then the
//! directory synced), so a reader never sees a partial checkpoint.
//!
//! Every read checks the weights against their digest, as the dataset's readers check each shard:
//! a file damaged in place (a flipped byte that still decodes as weights) is refused, naming the
//! file and how to redo its job, never loaded as another model. A reader names what it expected
//! and what it found: another model kind ([`ModelError::WrongKind`]), another network kind
//! ([`ModelError::WrongNetwork`]), another format version (an older one has no digest), another
//! layout ([`ModelError::LayoutMismatch`], from `load_for`).

use crate::config::TrainConfig;
use crate::error::{ModelError, Result, io};
use crate::regressor::RegressorMeta;
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use causarm_layout::Layout;
use causarm_layout::atomic::{AtomicFile, WriteError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::Path;

const MAGIC: &[u8; 8] = b"CAUSARM1";
/// The checkpoint format version this crate writes and reads (2: the header names its network's
/// kind; 3: and carries the SHA-256 of the weights, checked on every load).
pub const CHECKPOINT_FORMAT: u32 = 3;

/// The header's key for the digest of the weights (written beside the [`Header`]'s fields).
const DIGEST_KEY: &str = "weights_sha256";

/// What a damaged or outdated checkpoint's error tells the user to do.
const REDO: &str = "delete the file and rerun the stage that wrote it (it trains this model again)";

/// SHA-256 of `bytes`, lower-case hex (`sha256sum` prints the same).
fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// What a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// A [`crate::ForwardModel`].
    ForwardModel,
    /// A [`crate::InverseModel`] (its [`crate::ImKind`] is in the config).
    InverseModel,
    /// A [`crate::TrajectoryModel`].
    TrajectoryModel,
    /// A goal-conditioned [`crate::Policy`].
    Policy,
}

impl ModelKind {
    /// The kind as checkpoints spell it.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::ForwardModel => "forward_model",
            ModelKind::InverseModel => "inverse_model",
            ModelKind::TrajectoryModel => "trajectory_model",
            ModelKind::Policy => "policy",
        }
    }
}

/// The family of network a checkpoint's weights belong to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    /// A trunk of dense layers and dense heads (the forward and inverse models).
    Dense,
    /// Stacked recurrent layers with time-distributed heads (the trajectory model).
    Recurrent,
}

impl NetworkKind {
    /// The kind as checkpoints spell it.
    pub fn name(self) -> &'static str {
        match self {
            NetworkKind::Dense => "dense",
            NetworkKind::Recurrent => "recurrent",
        }
    }
}

/// The header's `network`: its kind, and the shape that kind needs (flattened beside it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct NetworkHeader {
    pub(crate) kind: NetworkKind,
    #[serde(flatten)]
    pub(crate) shape: serde_json::Map<String, serde_json::Value>,
}

impl NetworkHeader {
    /// `{"kind": kind, ..shape}`; `shape` must serialise to a JSON object.
    pub(crate) fn new(kind: NetworkKind, shape: &impl Serialize) -> Self {
        match serde_json::to_value(shape).expect("a network shape serialises") {
            serde_json::Value::Object(shape) => NetworkHeader { kind, shape },
            other => unreachable!("a network shape is a JSON object, not {other}"),
        }
    }

    /// The shape, read as the type its kind uses.
    pub(crate) fn shape<T: DeserializeOwned>(&self, path: &Path) -> Result<T> {
        serde_json::from_value(serde_json::Value::Object(self.shape.clone())).map_err(|e| ModelError::BadCheckpoint {
            path: path.to_owned(),
            reason: format!("{} network: {e}", self.kind.name()),
        })
    }
}

/// The JSON header of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Header {
    pub(crate) format: u32,
    pub(crate) kind: ModelKind,
    pub(crate) crate_version: String,
    pub(crate) layout: Layout,
    /// The model's own config (`FmConfig`, or `{kind, config}` for an inverse model).
    pub(crate) config: serde_json::Value,
    pub(crate) train: Option<TrainConfig>,
    pub(crate) regressor: RegressorMeta,
    pub(crate) network: NetworkHeader,
}

fn written(e: WriteError) -> ModelError {
    ModelError::Io { path: e.path, source: e.source }
}

/// Writes the checkpoint of `net` to `path` atomically, the digest of its weights in the header.
pub(crate) fn write(path: &Path, header: &Header, net: &impl Module) -> Result<()> {
    #[derive(Serialize)]
    struct Written<'a> {
        #[serde(flatten)]
        header: &'a Header,
        weights_sha256: String,
    }
    let weights = net.clone().into_record().into_bytes().map_err(|e| ModelError::Weights(format!("{e:?}")))?;
    let json = serde_json::to_vec(&Written { header, weights_sha256: sha256_hex(&weights) })
        .expect("a header always serialises");
    let mut f = AtomicFile::create(path).map_err(written)?;
    let tmp = causarm_layout::atomic::tmp_path(path);
    (|| {
        let f = f.file();
        f.write_all(MAGIC)?;
        f.write_all(&(json.len() as u64).to_le_bytes())?;
        f.write_all(&json)?;
        f.write_all(&weights)
    })()
    .map_err(io(tmp))?;
    f.commit().map_err(written)?;
    tracing::info!(path = %path.display(), kind = header.kind.name(), "checkpoint written");
    Ok(())
}

/// Reads the checkpoint at `path`, checking its weights against the digest in its header and that
/// it holds a model of kind `expected` whose network is of kind `network`; returns its header and
/// its weights (see [`load_weights`]).
pub(crate) fn read(path: &Path, expected: ModelKind, network: NetworkKind) -> Result<(Header, Bytes)> {
    let bad = |reason: String| ModelError::BadCheckpoint { path: path.to_owned(), reason };
    let bytes = std::fs::read(path).map_err(io(path))?;
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad("it does not start with the causarm checkpoint magic `CAUSARM1`".into()));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    let json = bytes
        .get(16..16usize.saturating_add(len))
        .ok_or_else(|| bad(format!("the header claims {len} bytes; the file is shorter")))?;
    // The format first: a header of another version need not parse as this one.
    #[derive(Deserialize)]
    struct Version {
        format: u32,
    }
    let version: Version = serde_json::from_slice(json).map_err(|e| bad(format!("header: {e}")))?;
    if version.format < CHECKPOINT_FORMAT {
        return Err(bad(format!(
            "it was written by an older causarm (checkpoint format {}; this one reads format \
             {CHECKPOINT_FORMAT}, whose header carries a digest of the weights): {REDO}",
            version.format
        )));
    }
    if version.format > CHECKPOINT_FORMAT {
        return Err(bad(format!(
            "it was written by a newer causarm (checkpoint format {}; this one reads format {CHECKPOINT_FORMAT})",
            version.format
        )));
    }
    let mut fields: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(json).map_err(|e| bad(format!("header: {e}")))?;
    let digest = match fields.remove(DIGEST_KEY) {
        Some(serde_json::Value::String(d)) => d,
        _ => return Err(bad(format!("its header has no `{DIGEST_KEY}` string (the file is damaged): {REDO}"))),
    };
    let weights = &bytes[16 + len..];
    let found = sha256_hex(weights);
    if found != digest {
        return Err(bad(format!(
            "its weights do not match the digest in its header (SHA-256 {found}, recorded {digest}): the file \
             was damaged after it was written; {REDO}"
        )));
    }
    let header: Header =
        serde_json::from_value(serde_json::Value::Object(fields)).map_err(|e| bad(format!("header: {e}")))?;
    if header.kind != expected {
        return Err(ModelError::WrongKind {
            path: path.to_owned(),
            expected: expected.name().into(),
            found: header.kind.name().into(),
        });
    }
    if header.network.kind != network {
        return Err(ModelError::WrongNetwork {
            path: path.to_owned(),
            expected: network.name().into(),
            found: header.network.kind.name().into(),
        });
    }
    header.layout.validate().map_err(|e| bad(format!("layout: {e}")))?;
    let weights = Bytes::from_bytes_vec(weights.to_vec());
    tracing::info!(path = %path.display(), kind = header.kind.name(), "checkpoint read");
    Ok((header, weights))
}

/// Loads `weights` (from [`read`]) into `empty`, a module of the checkpoint's shape.
pub(crate) fn load_weights<M: Module>(path: &Path, empty: M, weights: Bytes) -> Result<M> {
    let bad = |reason: String| ModelError::BadCheckpoint { path: path.to_owned(), reason };
    let record = ModuleRecord::from_bytes(weights).map_err(|e| bad(format!("weights: {e:?}")))?;
    empty.try_load_record(record).map_err(|e| bad(format!("weights do not fit the network: {e:?}")))
}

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

/// Writes `net` atomically to `path` as SafeTensors with PyTorch's names and `[out, in]` weights
/// (burn-store's `BurnToPyTorchAdapter`), the header JSON under the metadata key `causarm.header`.
pub(crate) fn export_safetensors(path: &Path, header: &Header, net: &impl Module) -> Result<()> {
    export_safetensors_renamed(path, header, net, &[])
}

/// [`export_safetensors`] with tensor names rewritten by `renames` (`(regex, replacement)`, in
/// order), e.g. Burn's `rnn.lstm.layers.0.weight_ih` to PyTorch's `rnn.weight_ih_l0`.
pub(crate) fn export_safetensors_renamed(
    path: &Path,
    header: &Header,
    net: &impl Module,
    renames: &[(&str, &str)],
) -> Result<()> {
    use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};
    let json = serde_json::to_string(header).expect("a header always serialises");
    let mut store =
        SafetensorsStore::from_bytes(None).with_to_adapter(BurnToPyTorchAdapter).metadata("causarm.header", json);
    for (from, to) in renames {
        store = store.with_key_remapping(from, *to);
    }
    net.save_into(&mut store).map_err(|e| ModelError::Weights(format!("safetensors: {e:?}")))?;
    let bytes = store.get_bytes().map_err(|e| ModelError::Weights(format!("safetensors: {e:?}")))?;
    let bytes = canonical_safetensors(&bytes)?;
    causarm_layout::atomic::write_atomic(path, &bytes).map_err(written)?;
    tracing::info!(path = %path.display(), "safetensors written");
    Ok(())
}
