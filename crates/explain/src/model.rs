//! The model seen two ways: a chain of dense layers (for DeepSHAP) and a batch-predict trait (for
//! KernelSHAP and exact Shapley values).

use crate::error::{ExplainError, Result, check_finite};
use crate::matrix::Matrix;
use crate::net::Net;
use crate::simd;
use faer::{MatMut, MatRef};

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

    /// The value of coalitions, what KernelSHAP and exact Shapley values spend their time on: for
    /// coalition `c`, `out[c * n_outputs() + j]` is the mean over background rows `b` of output `j`
    /// at the row that takes feature `features[k]` from `x` where `masks[c * features.len() + k]`,
    /// and every other feature from `b`.
    ///
    /// The default builds those synthetic rows and calls [`BatchModel::predict_batch`]; a model
    /// with structure to exploit may override it (the dense chains compute their affine first layer
    /// incrementally instead).
    fn coalition_means(&self, x: &[f64], background: &Matrix, features: &[usize], masks: &[bool], out: &mut [f64]) {
        synthetic_coalition_means(self, x, background, features, masks, out)
    }
}

/// Synthetic rows per model call in [`synthetic_coalition_means`].
const SYNTHETIC_ROWS: usize = 2048;

/// [`BatchModel::coalition_means`] by building the synthetic rows, in batches.
pub fn synthetic_coalition_means<M: BatchModel + ?Sized>(
    model: &M,
    x: &[f64],
    background: &Matrix,
    features: &[usize],
    masks: &[bool],
    out: &mut [f64],
) {
    let (d, o, nb, nf) = (model.n_inputs(), model.n_outputs(), background.rows(), features.len());
    if nf == 0 || nb == 0 {
        return;
    }
    let n_coal = masks.len() / nf;
    let per_batch = (SYNTHETIC_ROWS / nb).max(1);
    let mut synth = Vec::with_capacity(per_batch * nb * d);
    let mut pred = vec![0.0; per_batch * nb * o];
    for c0 in (0..n_coal).step_by(per_batch) {
        let nc = per_batch.min(n_coal - c0);
        synth.clear();
        for c in c0..c0 + nc {
            let m = &masks[c * nf..(c + 1) * nf];
            for b in 0..nb {
                let start = synth.len();
                synth.extend_from_slice(background.row(b));
                for (k, &f) in features.iter().enumerate() {
                    if m[k] {
                        synth[start + f] = x[f];
                    }
                }
            }
        }
        let rows = nc * nb;
        model.predict_batch(&synth, rows, &mut pred[..rows * o]);
        for k in 0..nc {
            let dst = &mut out[(c0 + k) * o..(c0 + k + 1) * o];
            dst.fill(0.0);
            for r in pred[k * nb * o..(k + 1) * nb * o].chunks_exact(o) {
                dst.iter_mut().zip(r).for_each(|(a, v)| *a += v);
            }
            dst.iter_mut().for_each(|a| *a /= nb as f64);
        }
    }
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
    fn coalition_means(&self, x: &[f64], background: &Matrix, features: &[usize], masks: &[bool], out: &mut [f64]) {
        (**self).coalition_means(x, background, features, masks, out)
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
    /// 2e-16 against libm), identical to what the batch kernels compute. A NaN gives NaN.
    pub fn apply(self, z: f64) -> f64 {
        match self {
            Activation::Identity => z,
            Activation::Relu => simd::relu(z),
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
        if dz.abs() > RESCALE_EPS { (a - a_ref) / dz } else { self.derivative(0.5 * (z + z_ref)) }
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
                weights[dst..dst + b.inputs].copy_from_slice(&b.weights[o * b.inputs..(o + 1) * b.inputs]);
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
}

/// A feed-forward network as a chain of [`DenseLayer`]s: the form DeepSHAP explains.
///
/// A trunk with several heads becomes one chain whose head layers are stacked (first head layer)
/// and block-diagonal (later ones); see [`DenseChain::trunk_with_heads`]. Wide block-diagonal
/// layers are detected from the zero pattern and evaluated block by block.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseChain {
    layers: Vec<DenseLayer>,
    net: Net<f64>,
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
        let net = Net::new(&layers);
        Ok(Self { layers, net })
    }

    /// A trunk followed by heads that all read the trunk's output; the chain's outputs are the
    /// heads' outputs concatenated in order. Each head's first layer is stacked with the others'
    /// and its later layers become block-diagonal layers, so layer `k` of every head must share
    /// its activation. A shorter head is padded at its end with identity layers, which is allowed
    /// where the other heads' layers are linear too. The trunk may be empty (heads then read the
    /// inputs directly).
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
            let act = heads.iter().find_map(|h| h.get(k).map(|l| l.activation)).expect("some head is this deep");
            let mut parts = Vec::with_capacity(heads.len());
            for (hi, head) in heads.iter().enumerate() {
                match head.get(k) {
                    Some(l) => parts.push(l.clone()),
                    None if act == Activation::Identity => {
                        parts.push(DenseLayer::identity(head.last().expect("non-empty").outputs)?)
                    }
                    None => {
                        return Err(ExplainError::InvalidArgument(format!(
                            "head {hi} has no layer {k}, and the other heads' layer {k} ({act:?}) is not linear, so it cannot be padded"
                        )));
                    }
                }
            }
            layers.push(if k == 0 { DenseLayer::stack(&parts)? } else { DenseLayer::block_diagonal(&parts)? });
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
        self.net.predict_batch(x, 1, &mut out);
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
        self.net.predict_batch(rows.as_slice(), rows.rows(), &mut out);
        Matrix::new(rows.rows(), self.n_outputs(), out)
    }

    /// The same network evaluated in `f32`, as the trained model (Burn) runs it: about twice as
    /// fast as a [`BatchModel`] (half the memory traffic, twice the vector width, a cheaper tanh),
    /// with outputs within about 1e-6 (relative) of the `f64` chain. Meant for KernelSHAP, whose
    /// cost is nothing but model evaluations; its efficiency property is unaffected, since `f(x)`
    /// and the background mean come from the same evaluator.
    pub fn to_f32(&self) -> DenseChainF32 {
        DenseChainF32 { net: Net::new(&self.layers) }
    }

    /// Pre-activations of layer `k` for the rows of `a` (any layout), into `z`.
    pub(crate) fn layer_forward(&self, k: usize, a: MatRef<'_, f64>, z: MatMut<'_, f64>) {
        self.net.layer_forward(k, a, z)
    }
}

impl BatchModel for DenseChain {
    fn n_inputs(&self) -> usize {
        DenseChain::n_inputs(self)
    }

    fn n_outputs(&self) -> usize {
        DenseChain::n_outputs(self)
    }

    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        self.net.predict_batch(inputs, rows, outputs)
    }

    fn coalition_means(&self, x: &[f64], background: &Matrix, features: &[usize], masks: &[bool], out: &mut [f64]) {
        self.net.coalition_means(x, background, features, masks, out)
    }
}

/// A [`DenseChain`] evaluated in `f32` (made by [`DenseChain::to_f32`]); a [`BatchModel`] that
/// takes and gives `f64`.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseChainF32 {
    net: Net<f32>,
}

impl BatchModel for DenseChainF32 {
    fn n_inputs(&self) -> usize {
        self.net.n_inputs()
    }

    fn n_outputs(&self) -> usize {
        self.net.n_outputs()
    }

    fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        self.net.predict_batch(inputs, rows, outputs)
    }

    fn coalition_means(&self, x: &[f64], background: &Matrix, features: &[usize], masks: &[bool], out: &mut [f64]) {
        self.net.coalition_means(x, background, features, masks, out)
    }
}
