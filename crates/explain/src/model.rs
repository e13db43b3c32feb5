//! The model seen two ways: a chain of dense layers (for DeepSHAP) and a batch-predict trait (for
//! KernelSHAP and exact Shapley values).

use crate::error::{ExplainError, Result, check_finite};
use crate::matrix::Matrix;
use crate::simd;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use std::ops::Range;

/// A model that predicts many rows at once: what KernelSHAP and exact Shapley values need.
///
/// Inputs and outputs are row-major. Implementations must be pure (the same rows give the same
/// outputs) and `Sync`, since the explainers call them from several threads.
pub trait BatchModel: Sync {
    /// Number of input features.
    fn n_inputs(&self) -> usize;
    /// Number of outputs.
    fn n_outputs(&self) -> usize;
    /// Predicts `rows` rows: `inputs` holds `rows * n_inputs()` values and `outputs`, which must be
    /// fully overwritten, holds `rows * n_outputs()`. The explainers always pass these lengths.
    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]);
}

impl<M: BatchModel + ?Sized> BatchModel for &M {
    fn n_inputs(&self) -> usize {
        (**self).n_inputs()
    }
    fn n_outputs(&self) -> usize {
        (**self).n_outputs()
    }
    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        (**self).predict_batch(inputs, rows, outputs)
    }
}

/// Any per-row function `f(input, output)` as a [`BatchModel`] (handy for tests and small models).
pub struct FnModel<F> {
    n_inputs: usize,
    n_outputs: usize,
    f: F,
}

impl<F> std::fmt::Debug for FnModel<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FnModel")
            .field("n_inputs", &self.n_inputs)
            .field("n_outputs", &self.n_outputs)
            .finish_non_exhaustive()
    }
}

impl<F: Fn(&[f64], &mut [f64]) + Sync> FnModel<F> {
    /// Wraps `f`, which reads one row of `n_inputs` values and writes `n_outputs` values.
    pub fn new(n_inputs: usize, n_outputs: usize, f: F) -> Self {
        Self { n_inputs, n_outputs, f }
    }
}

impl<F: Fn(&[f64], &mut [f64]) + Sync> BatchModel for FnModel<F> {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        for r in 0..rows {
            (self.f)(
                &inputs[r * self.n_inputs..(r + 1) * self.n_inputs],
                &mut outputs[r * self.n_outputs..(r + 1) * self.n_outputs],
            );
        }
    }
}

/// The elementwise nonlinearity after a dense layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Activation {
    /// `f(z) = z` (a linear layer).
    Identity,
    /// `f(z) = max(z, 0)`.
    Relu,
    /// `f(z) = tanh(z)`.
    Tanh,
    /// `f(z) = 1 / (1 + exp(-z))`.
    Sigmoid,
}

impl Activation {
    /// `f(z)`. Tanh and sigmoid use this crate's vectorisable exponential (absolute error about
    /// 2e-16 against libm), identical to what the batch kernels compute.
    pub fn apply(self, z: f64) -> f64 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Tanh => simd::tanh(z),
            Activation::Sigmoid => simd::sigmoid(z),
        }
    }

    /// `f'(z)` (ReLU's derivative at 0 is taken as 0).
    pub fn derivative(self, z: f64) -> f64 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => {
                if z > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Tanh => {
                let t = simd::tanh(z);
                1.0 - t * t
            }
            Activation::Sigmoid => {
                let s = simd::sigmoid(z);
                s * (1.0 - s)
            }
        }
    }

    /// DeepLIFT's rescale multiplier between pre-activations `z` and reference `z_ref` whose
    /// activations are `a` and `a_ref`: `(a - a_ref) / (z - z_ref)`, or `f'` at the midpoint when the
    /// two are closer than [`RESCALE_EPS`] (the quotient would lose its digits there).
    pub fn rescale(self, z: f64, z_ref: f64, a: f64, a_ref: f64) -> f64 {
        let dz = z - z_ref;
        if dz.abs() > RESCALE_EPS {
            (a - a_ref) / dz
        } else {
            self.derivative(0.5 * (z + z_ref))
        }
    }
}

/// Below this pre-activation difference the rescale rule falls back to the derivative. The
/// midpoint derivative errs by O(dz^3), so the attributions still sum to the output difference.
pub const RESCALE_EPS: f64 = 1e-7;

/// One dense layer `a = f(W x + b)`.
///
/// `weights` is row-major `outputs x inputs` (PyTorch's `nn.Linear` layout: row `o` holds the
/// weights into output `o`), stored as `f64` so that DeepSHAP's sums are exact to ~1e-12; a model
/// trained in `f32` converts losslessly with [`DenseLayer::from_f32`]. Burn's `Linear` stores its
/// weight as `inputs x outputs`; use [`DenseLayer::from_input_major`] for that layout.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseLayer {
    inputs: usize,
    outputs: usize,
    weights: Vec<f64>,
    bias: Vec<f64>,
    activation: Activation,
}

impl DenseLayer {
    /// A layer from `inputs`, `outputs`, row-major `outputs x inputs` weights and `outputs` biases.
    pub fn new(
        inputs: usize,
        outputs: usize,
        weights: Vec<f64>,
        bias: Vec<f64>,
        activation: Activation,
    ) -> Result<Self> {
        if inputs == 0 || outputs == 0 {
            return Err(ExplainError::InvalidArgument(format!(
                "a dense layer needs at least one input and one output, got {inputs} x {outputs}"
            )));
        }
        if weights.len() != inputs * outputs {
            return Err(ExplainError::LengthMismatch {
                what: format!("weights of a {inputs} -> {outputs} layer"),
                expected: inputs * outputs,
                got: weights.len(),
            });
        }
        if bias.len() != outputs {
            return Err(ExplainError::LengthMismatch {
                what: format!("bias of a {inputs} -> {outputs} layer"),
                expected: outputs,
                got: bias.len(),
            });
        }
        check_finite(|| "layer weights".into(), &weights)?;
        check_finite(|| "layer bias".into(), &bias)?;
        Ok(Self { inputs, outputs, weights, bias, activation })
    }

    /// [`DenseLayer::new`] from `f32` weights and biases (converted losslessly).
    pub fn from_f32(
        inputs: usize,
        outputs: usize,
        weights: &[f32],
        bias: &[f32],
        activation: Activation,
    ) -> Result<Self> {
        let w = weights.iter().map(|&v| f64::from(v)).collect();
        let b = bias.iter().map(|&v| f64::from(v)).collect();
        Self::new(inputs, outputs, w, b, activation)
    }

    /// A layer from row-major `inputs x outputs` weights (Burn's `Linear` layout), transposed here.
    pub fn from_input_major(
        inputs: usize,
        outputs: usize,
        weights: &[f64],
        bias: Vec<f64>,
        activation: Activation,
    ) -> Result<Self> {
        if weights.len() != inputs * outputs {
            return Err(ExplainError::LengthMismatch {
                what: format!("input-major weights of a {inputs} -> {outputs} layer"),
                expected: inputs * outputs,
                got: weights.len(),
            });
        }
        let mut w = vec![0.0; inputs * outputs];
        for i in 0..inputs {
            for o in 0..outputs {
                w[o * inputs + i] = weights[i * outputs + o];
            }
        }
        Self::new(inputs, outputs, w, bias, activation)
    }

    /// The `n -> n` identity layer (identity weights, zero bias, no nonlinearity); it pads heads of
    /// unequal depth in [`DenseChain::trunk_with_heads`] without changing any attribution.
    pub fn identity(n: usize) -> Result<Self> {
        let mut w = vec![0.0; n * n];
        for i in 0..n {
            w[i * n + i] = 1.0;
        }
        Self::new(n, n, w, vec![0.0; n], Activation::Identity)
    }

    /// Layers that read the same input, side by side: their outputs are concatenated (how the
    /// first layers of several heads read one trunk). All must share input count and activation.
    pub fn stack(layers: &[DenseLayer]) -> Result<Self> {
        let first = layers.first().ok_or(ExplainError::Empty("the layers to stack"))?;
        let mut weights = Vec::new();
        let mut bias = Vec::new();
        for (k, l) in layers.iter().enumerate() {
            if l.inputs != first.inputs {
                return Err(ExplainError::InvalidArgument(format!(
                    "stacked layer {k} takes {} inputs, layer 0 takes {}",
                    l.inputs, first.inputs
                )));
            }
            if l.activation != first.activation {
                return Err(ExplainError::InvalidArgument(format!(
                    "stacked layer {k} has activation {:?}, layer 0 has {:?}",
                    l.activation, first.activation
                )));
            }
            weights.extend_from_slice(&l.weights);
            bias.extend_from_slice(&l.bias);
        }
        Self::new(first.inputs, bias.len(), weights, bias, first.activation)
    }

    /// Block-diagonal layer: block `k` reads the `k`-th slice of the input and writes the `k`-th
    /// slice of the output (how the later layers of several heads run in one layer). All blocks
    /// must share their activation.
    pub fn block_diagonal(blocks: &[DenseLayer]) -> Result<Self> {
        let first = blocks.first().ok_or(ExplainError::Empty("the blocks of a block-diagonal layer"))?;
        let inputs: usize = blocks.iter().map(|b| b.inputs).sum();
        let outputs: usize = blocks.iter().map(|b| b.outputs).sum();
        let mut weights = vec![0.0; inputs * outputs];
        let mut bias = Vec::with_capacity(outputs);
        let (mut i0, mut o0) = (0, 0);
        for (k, b) in blocks.iter().enumerate() {
            if b.activation != first.activation {
                return Err(ExplainError::InvalidArgument(format!(
                    "block {k} has activation {:?}, block 0 has {:?}",
                    b.activation, first.activation
                )));
            }
            for o in 0..b.outputs {
                let dst = (o0 + o) * inputs + i0;
                weights[dst..dst + b.inputs]
                    .copy_from_slice(&b.weights[o * b.inputs..(o + 1) * b.inputs]);
            }
            bias.extend_from_slice(&b.bias);
            i0 += b.inputs;
            o0 += b.outputs;
        }
        Self::new(inputs, outputs, weights, bias, first.activation)
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Row-major `outputs x inputs` weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The weight from input `i` into output `o`.
    pub fn weight(&self, o: usize, i: usize) -> f64 {
        assert!(i < self.inputs, "input {i} out of range ({} inputs)", self.inputs);
        self.weights[o * self.inputs + i]
    }

    /// The biases, one per output.
    pub fn bias(&self) -> &[f64] {
        &self.bias
    }

    /// The nonlinearity after the affine map.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// The weights as a faer view, `outputs x inputs`.
    pub(crate) fn w(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.weights, self.outputs, self.inputs)
    }
}

/// A contiguous diagonal block of a layer: these outputs read only these inputs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Block {
    pub(crate) outputs: Range<usize>,
    pub(crate) inputs: Range<usize>,
}

/// Finds a block-diagonal structure in the nonzero pattern of `layer`, if that saves at least a
/// quarter of the multiply-adds (the heads' output layer saves six sevenths).
fn detect_blocks(layer: &DenseLayer) -> Option<Vec<Block>> {
    let mut blocks: Vec<Block> = Vec::new();
    for o in 0..layer.outputs {
        let row = &layer.weights[o * layer.inputs..(o + 1) * layer.inputs];
        let first = row.iter().position(|&w| w != 0.0);
        let span = first.map(|f| f..row.iter().rposition(|&w| w != 0.0).unwrap_or(f) + 1);
        match (blocks.last_mut(), span) {
            (None, span) => blocks.push(Block { outputs: o..o + 1, inputs: span.unwrap_or(0..0) }),
            (Some(cur), None) => cur.outputs.end = o + 1,
            (Some(cur), Some(span)) => {
                if cur.inputs.is_empty() || span.start < cur.inputs.end {
                    // Overlaps the current block (or the block had no inputs yet): merge, as long
                    // as it does not reach back into an earlier block.
                    let prev_end = blocks.len().checked_sub(2).map_or(0, |p| blocks[p].inputs.end);
                    if span.start < prev_end {
                        return None;
                    }
                    let cur = blocks.last_mut().expect("non-empty");
                    let start = if cur.inputs.is_empty() { span.start } else { cur.inputs.start.min(span.start) };
                    cur.inputs = start..cur.inputs.end.max(span.end);
                    cur.outputs.end = o + 1;
                } else {
                    blocks.push(Block { outputs: o..o + 1, inputs: span });
                }
            }
        }
    }
    let area: usize = blocks.iter().map(|b| b.outputs.len() * b.inputs.len()).sum();
    (blocks.len() > 1 && area * 4 <= layer.inputs * layer.outputs * 3).then_some(blocks)
}

/// A feed-forward network as a chain of [`DenseLayer`]s: the form DeepSHAP explains.
///
/// A trunk with several heads becomes one chain whose head layers are stacked (first head layer)
/// and block-diagonal (later ones); see [`DenseChain::trunk_with_heads`]. Block-diagonal layers are
/// detected from the zero pattern and evaluated block by block.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseChain {
    layers: Vec<DenseLayer>,
    blocks: Vec<Option<Vec<Block>>>,
}

impl DenseChain {
    /// A chain from its layers, first to last; consecutive layers must fit together.
    pub fn new(layers: Vec<DenseLayer>) -> Result<Self> {
        if layers.is_empty() {
            return Err(ExplainError::Empty("the layer chain"));
        }
        for k in 1..layers.len() {
            if layers[k].inputs != layers[k - 1].outputs {
                return Err(ExplainError::LayerMismatch {
                    layer: k,
                    inputs: layers[k].inputs,
                    previous_outputs: layers[k - 1].outputs,
                });
            }
        }
        let blocks = layers.iter().map(detect_blocks).collect();
        Ok(Self { layers, blocks })
    }

    /// A trunk followed by heads that all read the trunk's output; the chain's outputs are the
    /// heads' outputs concatenated in order. Heads may differ in depth (shorter ones are padded with
    /// identity layers at their end), but layer `k` of every head that has one must share its
    /// activation. The trunk may be empty (heads then read the inputs directly).
    pub fn trunk_with_heads(trunk: Vec<DenseLayer>, heads: Vec<Vec<DenseLayer>>) -> Result<Self> {
        if heads.is_empty() {
            return Err(ExplainError::Empty("the list of heads"));
        }
        if let Some(h) = heads.iter().position(|h| h.is_empty()) {
            return Err(ExplainError::InvalidArgument(format!("head {h} has no layers")));
        }
        let depth = heads.iter().map(Vec::len).max().expect("non-empty");
        let mut layers = trunk;
        for k in 0..depth {
            let parts: Vec<DenseLayer> = heads
                .iter()
                .map(|h| match h.get(k) {
                    Some(l) => Ok(l.clone()),
                    None => DenseLayer::identity(h.last().expect("non-empty").outputs),
                })
                .collect::<Result<_>>()?;
            // Padding layers are linear; they adopt the activation of the real layers at this depth
            // only if there is none to adopt (all real ones are linear too).
            let act = heads.iter().find_map(|h| h.get(k).map(|l| l.activation)).expect("depth");
            for (hi, p) in parts.iter().enumerate() {
                if heads[hi].get(k).is_none() && act != Activation::Identity {
                    return Err(ExplainError::InvalidArgument(format!(
                        "head {hi} is shorter than layer {k}, whose activation {act:?} is not the identity; pad it with a linear layer"
                    )));
                }
                let _ = p;
            }
            let layer = if k == 0 { DenseLayer::stack(&parts)? } else { DenseLayer::block_diagonal(&parts)? };
            layers.push(layer);
        }
        Self::new(layers)
    }

    /// The layers, first to last.
    pub fn layers(&self) -> &[DenseLayer] {
        &self.layers
    }

    /// Number of inputs of the first layer.
    pub fn n_inputs(&self) -> usize {
        self.layers[0].inputs
    }

    /// Number of outputs of the last layer.
    pub fn n_outputs(&self) -> usize {
        self.layers.last().expect("non-empty").outputs
    }

    /// Predicts one row.
    pub fn predict(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.n_inputs() {
            return Err(ExplainError::FeatureCountMismatch {
                what: "the input row",
                expected: self.n_inputs(),
                got: x.len(),
            });
        }
        let mut out = vec![0.0; self.n_outputs()];
        self.predict_batch(x, 1, &mut out);
        Ok(out)
    }

    /// Predicts every row of `rows`.
    pub fn predict_rows(&self, rows: &Matrix) -> Result<Matrix> {
        if rows.cols() != self.n_inputs() {
            return Err(ExplainError::FeatureCountMismatch {
                what: "rows",
                expected: self.n_inputs(),
                got: rows.cols(),
            });
        }
        let mut out = vec![0.0; rows.rows() * self.n_outputs()];
        self.predict_batch(rows.as_slice(), rows.rows(), &mut out);
        Matrix::new(rows.rows(), self.n_outputs(), out)
    }

    /// The block structure found in layer `k`, if any.
    pub(crate) fn blocks(&self, k: usize) -> Option<&[Block]> {
        self.blocks[k].as_deref()
    }

    /// Layer `k` on `n` rows: `z = a W^T + b` into `z` (row-major `n x outputs`), then the
    /// activation in place. `a` is row-major `n x inputs`.
    pub(crate) fn layer_forward(&self, k: usize, a: MatRef<'_, f64>, mut z: MatMut<'_, f64>) {
        let layer = &self.layers[k];
        let n = a.nrows();
        for r in 0..n {
            for (o, &b) in layer.bias.iter().enumerate() {
                z[(r, o)] = b;
            }
        }
        let w = layer.w();
        match self.blocks(k) {
            None => matmul(z.as_mut(), Accum::Add, a, w.transpose(), 1.0, Par::Seq),
            Some(blocks) => {
                for b in blocks.iter().filter(|b| !b.inputs.is_empty()) {
                    matmul(
                        z.as_mut().subcols_mut(b.outputs.start, b.outputs.len()),
                        Accum::Add,
                        a.subcols(b.inputs.start, b.inputs.len()),
                        w.submatrix(b.outputs.start, b.inputs.start, b.outputs.len(), b.inputs.len())
                            .transpose(),
                        1.0,
                        Par::Seq,
                    );
                }
            }
        }
    }
}

/// Rows per forward block: the activations of one block stay in the L2 cache.
const FORWARD_BLOCK: usize = 512;

impl BatchModel for DenseChain {
    fn n_inputs(&self) -> usize {
        DenseChain::n_inputs(self)
    }

    fn n_outputs(&self) -> usize {
        DenseChain::n_outputs(self)
    }

    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        let (d, o) = (self.n_inputs(), self.n_outputs());
        assert_eq!(inputs.len(), rows * d, "predict_batch: input length");
        assert_eq!(outputs.len(), rows * o, "predict_batch: output length");
        let widest = self.layers.iter().map(|l| l.outputs).max().expect("non-empty");
        let mut bufs = [vec![0.0; FORWARD_BLOCK * widest], vec![0.0; FORWARD_BLOCK * widest]];
        for start in (0..rows).step_by(FORWARD_BLOCK) {
            let n = FORWARD_BLOCK.min(rows - start);
            let x = MatRef::from_row_major_slice(&inputs[start * d..(start + n) * d], n, d);
            let last = self.layers.len() - 1;
            for (k, layer) in self.layers.iter().enumerate() {
                let (cur, prev) = if k % 2 == 0 {
                    let [a, b] = &mut bufs;
                    (a, &*b)
                } else {
                    let [a, b] = &mut bufs;
                    (b, &*a)
                };
                let input = if k == 0 {
                    x
                } else {
                    MatRef::from_row_major_slice(&prev[..n * layer.inputs], n, layer.inputs)
                };
                let dst: &mut [f64] = if k == last {
                    &mut outputs[start * o..(start + n) * o]
                } else {
                    &mut cur[..n * layer.outputs]
                };
                self.layer_forward(k, input, MatMut::from_row_major_slice_mut(dst, n, layer.outputs));
                simd::apply_in_place(layer.activation, dst);
            }
        }
    }
}
