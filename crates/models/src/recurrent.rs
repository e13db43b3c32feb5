//! Fused LSTM and GRU stacks in PyTorch's layout, for the trajectory model.
//!
//! Each layer holds one input weight `weight_ih` (`[4H, in]` for the LSTM, `[3H, in]` for the GRU),
//! one recurrent weight `weight_hh` (`[4H, H]` / `[3H, H]`) and both biases, in PyTorch's names,
//! layout and gate order (LSTM i, f, g, o; GRU r, z, n), with PyTorch's equations:
//!
//! ```text
//! LSTM  i, f, o = sigmoid(W_i* x + b_i* + W_h* h + b_h*)     g = tanh(W_ig x + b_ig + W_hg h + b_hg)
//!       c' = f c + i g                                      h' = o tanh(c')
//! GRU   r, z = sigmoid(W_i* x + b_i* + W_h* h + b_h*)
//!       n = tanh(W_in x + b_in + r (W_hn h + b_hn))          h' = (1 - z) n + z h
//! ```
//!
//! Inputs are batch-first `[batch, time, features]`; the output is the last layer's hidden state
//! at every step, `[batch, time, H]`, and the final states are `[layers, batch, H]` (PyTorch's
//! `h_n`, `c_n`).
//!
//! # How it runs
//! On Burn's flex backend (plain, or under autodiff without gradient checkpointing) each layer is
//! one custom autodiff operation on its input and parameters. The forward runs the steps: per
//! step the input projection `x_t W_ih^T` and the recurrent product `h W_hh^T` (both weights
//! packed once per call, accumulated into one buffer while it is hot in cache; measured faster
//! than one product over all steps first) and one fused, vectorised pointwise pass, keeping the
//! gate activations. The batch rows never interact, so the batch is split into one range per
//! rayon thread and each range runs the whole sequence on its own thread. The backward is
//! hand-written backpropagation through time (per step, per batch range, one product for the
//! hidden state's gradient), then one product each over all steps for `dW_hh`, `dW_ih` and the
//! input's gradient. All products go through [`crate::kernels::gemm`] (an AVX-512 kernel where
//! the CPU has it, a portable one elsewhere); each output entry is summed in the same order
//! whatever the thread count, so results are the same bit for bit on any number of threads. The
//! gate nonlinearities are the rational approximations of [`crate::activation`] (within 3e-7 of
//! the exact ones). On other backends (and in [`Lstm::forward_unfused`] /
//! [`Gru::forward_unfused`]) each step is plain Burn operations; the per-step outputs are
//! collected and stacked once (no `slice_assign`).
//!
//! Weights are drawn from a caller's ChaCha8 generator (PyTorch's `U(-1/sqrt(H), 1/sqrt(H))`, in
//! PyTorch's order), never from Burn's global generator, and the parameters are numbered in module
//! order (see [`Lstm::with_param_ids_from`]), so the same seed gives the same bytes.
//!
//! # Files
//! * `layer.rs`: [`RecurrentConfig`], [`RecurrentPath`], the stacks' types, their weights'
//!   initialisation and the parameters' numbering.
//! * `state_dict.rs`: PyTorch's state dict of a stack and [`write_safetensors`].
//! * `lstm.rs`, `gru.rs`: each cell's stack forward, its fused layer forward and backward and its
//!   autodiff node.
//! * `fused.rs`: what the fused layers share: sizes, operands, saved values and the gradients by
//!   name ([`fused::LayerGrads`]).
//! * `batch.rs`: the split of the batch over threads and the time-major / batch-major copies.
//! * `autodiff.rs`: a fused layer as one custom operation of Burn's autodiff on flex.
//! * `reference.rs`: the unfused path, step by step in Burn's operations.

mod autodiff;
mod batch;
mod fused;
mod gru;
mod layer;
mod lstm;
mod reference;
mod state_dict;

pub use layer::{Gru, Lstm, LstmState, RecurrentConfig, RecurrentLayer, RecurrentPath};
pub use state_dict::{NamedTensor, write_safetensors};
