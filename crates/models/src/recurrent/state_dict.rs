//! A stack's parameters under PyTorch's names (its state dict) and back, and the SafeTensors
//! file `torch.nn`'s `load_state_dict` takes.

use super::layer::{Gru, Lstm, RecurrentLayer, param1, param2};
use crate::error::{ModelError, Result};
use burn::tensor::{Device, TensorData};
use std::path::Path;

/// `(name, shape, values)` of every parameter under PyTorch's names.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

fn state_dict(layers: &[RecurrentLayer]) -> Vec<NamedTensor> {
    let mut out = Vec::with_capacity(4 * layers.len());
    for (l, layer) in layers.iter().enumerate() {
        let mut push = |name: &str, shape: Vec<usize>, t: TensorData| {
            let v = t.convert::<f32>().try_into_vec::<f32>().expect("f32 weights");
            out.push((format!("{name}_l{l}"), shape, v));
        };
        push("weight_ih", layer.weight_ih.dims().to_vec(), layer.weight_ih.val().into_data());
        push("weight_hh", layer.weight_hh.dims().to_vec(), layer.weight_hh.val().into_data());
        push("bias_ih", layer.bias_ih.dims().to_vec(), layer.bias_ih.val().into_data());
        push("bias_hh", layer.bias_hh.dims().to_vec(), layer.bias_hh.val().into_data());
    }
    out
}

fn from_state_dict(tensors: &[NamedTensor], gates: usize, device: &Device) -> Result<Vec<RecurrentLayer>> {
    let bad = |reason: String| ModelError::InvalidConfig { field: "recurrent state dict".into(), reason };
    let find =
        |name: String| tensors.iter().find(|t| t.0 == name).ok_or_else(|| bad(format!("has no tensor `{name}`")));
    let layers = (0..).take_while(|l| tensors.iter().any(|t| t.0 == format!("weight_ih_l{l}"))).count();
    if layers == 0 {
        return Err(bad("has no `weight_ih_l0`".into()));
    }
    let mut out = Vec::with_capacity(layers);
    for l in 0..layers {
        let (_, s_ih, w_ih) = find(format!("weight_ih_l{l}"))?;
        let (_, s_hh, w_hh) = find(format!("weight_hh_l{l}"))?;
        let (_, s_bi, b_ih) = find(format!("bias_ih_l{l}"))?;
        let (_, s_bh, b_hh) = find(format!("bias_hh_l{l}"))?;
        let gh = s_hh.first().copied().unwrap_or(0);
        let h = gh / gates;
        let ok = s_hh.len() == 2
            && gh == gates * h
            && s_hh[1] == h
            && s_ih.len() == 2
            && s_ih[0] == gh
            && s_bi == &[gh]
            && s_bh == &[gh]
            && w_ih.len() == s_ih.iter().product::<usize>()
            && w_hh.len() == gh * h
            && b_ih.len() == gh
            && b_hh.len() == gh;
        if !ok {
            return Err(bad(format!(
                "layer {l}: shapes {s_ih:?} {s_hh:?} {s_bi:?} {s_bh:?} are not those of {gates} gates"
            )));
        }
        out.push(RecurrentLayer {
            weight_ih: param2(w_ih.clone(), [gh, s_ih[1]], device),
            weight_hh: param2(w_hh.clone(), [gh, h], device),
            bias_ih: param1(b_ih.clone(), device),
            bias_hh: param1(b_hh.clone(), device),
        });
    }
    Ok(out)
}

/// Writes `tensors` as a SafeTensors file (F32, little-endian; header keys sorted, padded to 8
/// bytes), atomically through [`causarm_layout::atomic`] (a synced temporary file renamed over
/// `path`, then the directory synced).
pub fn write_safetensors(path: impl AsRef<Path>, tensors: &[NamedTensor]) -> Result<()> {
    let path = path.as_ref();
    let mut sorted: Vec<&NamedTensor> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let mut header = serde_json::Map::new();
    let mut offset = 0usize;
    for (name, shape, values) in &sorted {
        let end = offset + 4 * values.len();
        header
            .insert(name.clone(), serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [offset, end] }));
        offset = end;
    }
    let mut text = serde_json::to_vec(&serde_json::Value::Object(header)).expect("a JSON map serialises");
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut bytes = Vec::with_capacity(8 + text.len() + offset);
    bytes.extend_from_slice(&(text.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&text);
    for (_, _, values) in &sorted {
        for v in values.iter() {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    causarm_layout::atomic::write_atomic(path, &bytes)
        .map_err(|e| ModelError::Io { path: e.path, source: e.source })?;
    Ok(())
}

// The state dict of both stacks (`$gates` gates per layer).
macro_rules! stack_state_dict {
    ($ty:ident, $gates:expr) => {
        impl $ty {
            /// Every parameter as `(name, shape, values)` with PyTorch's names and layouts
            /// (`weight_ih_l0` `[G H, in]`, `weight_hh_l0` `[G H, H]`, `bias_ih_l0`, `bias_hh_l0`,
            /// then `_l1`, ...): what `load_state_dict` of the matching `torch.nn` module takes.
            pub fn state_dict(&self) -> Vec<NamedTensor> {
                state_dict(&self.layers)
            }

            /// A stack from PyTorch-named tensors (as [`Self::state_dict`] gives them), its
            /// parameters numbered from 0.
            pub fn from_state_dict(tensors: &[NamedTensor], device: &Device) -> Result<Self> {
                Ok($ty { layers: from_state_dict(tensors, $gates, device)? }.with_param_ids_from(0))
            }

            /// Writes [`Self::state_dict`] as a SafeTensors file that
            /// `module.load_state_dict(safetensors.torch.load_file(path))` takes as it is.
            pub fn export_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
                write_safetensors(path, &self.state_dict())
            }
        }
    };
}

stack_state_dict!(Lstm, 4);
stack_state_dict!(Gru, 3);
