//! The fused LSTM / GRU stacks (issue 11) against Burn's own `nn::Lstm` / `nn::Gru` with the same
//! weights, against PyTorch's equations written out in f64, and their gradients against central
//! finite differences of that f64 reference; the fused tanh against Burn's.

use burn::module::Param;
use burn::nn::{GateController, GruConfig, Linear, LstmConfig};
use burn::tensor::{Device, Tensor, TensorData};
use causarm_models::activation::{fast_tanh, fused_tanh, sigmoid_tanh, tanh_approx};
use causarm_models::{Gru, Lstm, LstmState, NamedTensor, RecurrentConfig, RecurrentPath};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-1.0..1.0f32)).collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    let d = max_diff(a, b);
    assert!(d <= tol, "{what}: max |difference| {d:e} > {tol:e}");
}

fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn get<'a>(sd: &'a [NamedTensor], name: &str) -> &'a NamedTensor {
    sd.iter().find(|t| t.0 == name).unwrap_or_else(|| panic!("no tensor {name}"))
}

/// Rows `k H .. (k + 1) H` of a `[G H, cols]` PyTorch weight, transposed to Burn's `[cols, H]`.
fn block_t(w: &[f32], cols: usize, h: usize, k: usize) -> Vec<f32> {
    let mut out = vec![0.0; cols * h];
    for r in 0..h {
        for c in 0..cols {
            out[c * h + r] = w[(k * h + r) * cols + c];
        }
    }
    out
}

/// Burn's gate `k` with the weights of PyTorch-layout tensors of layer `l`.
fn gate(sd: &[NamedTensor], l: usize, k: usize, h: usize, device: &Device) -> GateController {
    let (_, s_ih, w_ih) = get(sd, &format!("weight_ih_l{l}"));
    let (_, _, w_hh) = get(sd, &format!("weight_hh_l{l}"));
    let (_, _, b_ih) = get(sd, &format!("bias_ih_l{l}"));
    let (_, _, b_hh) = get(sd, &format!("bias_hh_l{l}"));
    let inputs = s_ih[1];
    let linear = |w: Vec<f32>, rows: usize, b: &[f32]| Linear {
        weight: Param::from_data(TensorData::new(w, [rows, h]), device),
        bias: Some(Param::from_data(TensorData::new(b[k * h..(k + 1) * h].to_vec(), [h]), device)),
    };
    GateController {
        input_transform: linear(block_t(w_ih, inputs, h, k), inputs, b_ih),
        hidden_transform: linear(block_t(w_hh, h, h, k), h, b_hh),
    }
}

fn burn_lstm(sd: &[NamedTensor], layers: usize, input: usize, h: usize, device: &Device) -> Vec<burn::nn::Lstm> {
    (0..layers)
        .map(|l| {
            let mut m = LstmConfig::new(if l == 0 { input } else { h }, h, true).init(device);
            m.input_gate = gate(sd, l, 0, h, device);
            m.forget_gate = Some(gate(sd, l, 1, h, device));
            m.cell_gate = gate(sd, l, 2, h, device);
            m.output_gate = gate(sd, l, 3, h, device);
            m
        })
        .collect()
}

fn burn_gru(sd: &[NamedTensor], layers: usize, input: usize, h: usize, device: &Device) -> Vec<burn::nn::Gru> {
    (0..layers)
        .map(|l| {
            let mut m = GruConfig::new(if l == 0 { input } else { h }, h, true).with_reset_after(true).init(device);
            m.reset_gate = gate(sd, l, 0, h, device);
            m.update_gate = gate(sd, l, 1, h, device);
            m.new_gate = gate(sd, l, 2, h, device);
            m
        })
        .collect()
}

const B: usize = 3;
const T: usize = 7;
const IN: usize = 5;
const H: usize = 6;
const L: usize = 2;

fn lstm(seed: u64, device: &Device) -> Lstm {
    RecurrentConfig::new(IN, H, L).init_lstm(&mut ChaCha8Rng::seed_from_u64(seed), device).unwrap()
}

fn gru(seed: u64, device: &Device) -> Gru {
    RecurrentConfig::new(IN, H, L).init_gru(&mut ChaCha8Rng::seed_from_u64(seed), device).unwrap()
}

#[test]
fn lstm_forward_equals_burns_lstm() {
    let device = Device::flex();
    let ours = lstm(1, &device);
    let theirs = burn_lstm(&ours.state_dict(), L, IN, H, &device);
    let x = random(B * T * IN, 2);
    let mut seq = tensor(x.clone(), [B, T, IN], &device);
    let mut h_n = Vec::new();
    let mut c_n = Vec::new();
    for m in &theirs {
        let (out, state) = m.forward(seq, None);
        h_n.extend(values(state.hidden));
        c_n.extend(values(state.cell));
        seq = out;
    }
    let expected = values(seq);
    for ad in [false, true] {
        let dev = if ad { device.clone().autodiff() } else { device.clone() };
        let ours = lstm(1, &dev);
        for fused in [true, false] {
            let x = tensor(x.clone(), [B, T, IN], &dev);
            let (out, state) = if fused { ours.forward(x, None) } else { ours.forward_unfused(x, None) };
            let what = format!("LSTM (fused {fused}, autodiff {ad})");
            assert_eq!(out.dims(), [B, T, H]);
            assert_close(&what, &values(out), &expected, 1e-5);
            assert_close(&format!("{what} h_n"), &values(state.h), &h_n, 1e-5);
            assert_close(&format!("{what} c_n"), &values(state.c), &c_n, 1e-5);
        }
    }
}

#[test]
fn gru_forward_equals_burns_gru() {
    let device = Device::flex();
    let ours = gru(3, &device);
    let theirs = burn_gru(&ours.state_dict(), L, IN, H, &device);
    let x = random(B * T * IN, 4);
    let mut seq = tensor(x.clone(), [B, T, IN], &device);
    for m in &theirs {
        seq = m.forward(seq, None);
    }
    let expected = values(seq);
    for ad in [false, true] {
        let dev = if ad { device.clone().autodiff() } else { device.clone() };
        let ours = gru(3, &dev);
        for fused in [true, false] {
            let x = tensor(x.clone(), [B, T, IN], &dev);
            let (out, h_n) = if fused { ours.forward(x, None) } else { ours.forward_unfused(x, None) };
            let what = format!("GRU (fused {fused}, autodiff {ad})");
            let out = values(out);
            assert_close(&what, &out, &expected, 1e-5);
            // The last layer's final state is its last output.
            let h_n = values(h_n);
            for b in 0..B {
                let last = &out[(b * T + T - 1) * H..(b * T + T) * H];
                assert_close(
                    &format!("{what} h_n"),
                    &h_n[(L - 1) * B * H + b * H..(L - 1) * B * H + (b + 1) * H],
                    last,
                    0.0,
                );
            }
        }
    }
}

// --- PyTorch's equations in f64 ------------------------------------------------------------------

/// A stack's weights in f64: per layer `(w_ih, w_hh, b_ih, b_hh, inputs)`.
type Weights = Vec<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, usize)>;

fn weights64(sd: &[NamedTensor], layers: usize) -> Weights {
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    (0..layers)
        .map(|l| {
            let (_, s, w_ih) = get(sd, &format!("weight_ih_l{l}"));
            (
                f(w_ih),
                f(&get(sd, &format!("weight_hh_l{l}")).2),
                f(&get(sd, &format!("bias_ih_l{l}")).2),
                f(&get(sd, &format!("bias_hh_l{l}")).2),
                s[1],
            )
        })
        .collect()
}

fn sig(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// `W v + b` for a `[rows, cols]` row-major `W`.
fn affine(w: &[f64], b: &[f64], v: &[f64]) -> Vec<f64> {
    let cols = v.len();
    b.iter().enumerate().map(|(r, &bias)| bias + (0..cols).map(|c| w[r * cols + c] * v[c]).sum::<f64>()).collect()
}

/// The f64 LSTM: outputs `[B, T, H]`, `h_n`, `c_n` `[L, B, H]`, from states `[L, B, H]`.
fn lstm64(w: &Weights, x: &[f64], h0: &[f64], c0: &[f64], h: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let b = h0.len() / w.len() / h;
    let t = x.len() / b / w[0].4;
    let mut seq: Vec<Vec<Vec<f64>>> =
        (0..b).map(|i| (0..t).map(|s| x[(i * t + s) * w[0].4..][..w[0].4].to_vec()).collect()).collect();
    let (mut hn, mut cn) = (Vec::new(), Vec::new());
    for (l, (w_ih, w_hh, b_ih, b_hh, _)) in w.iter().enumerate() {
        for (i, steps) in seq.iter_mut().enumerate() {
            let mut hs = h0[(l * b + i) * h..][..h].to_vec();
            let mut cs = c0[(l * b + i) * h..][..h].to_vec();
            for xt in steps.iter_mut() {
                let a = affine(w_ih, b_ih, xt);
                let r = affine(w_hh, b_hh, &hs);
                for j in 0..h {
                    let ig = sig(a[j] + r[j]);
                    let fg = sig(a[h + j] + r[h + j]);
                    let gg = (a[2 * h + j] + r[2 * h + j]).tanh();
                    let og = sig(a[3 * h + j] + r[3 * h + j]);
                    cs[j] = fg * cs[j] + ig * gg;
                    hs[j] = og * cs[j].tanh();
                }
                *xt = hs.clone();
            }
            hn.push(hs);
            cn.push(cs);
        }
    }
    (seq.concat().concat(), hn.concat(), cn.concat())
}

/// The f64 GRU (reset applied after the recurrent product, as `torch.nn.GRU`).
fn gru64(w: &Weights, x: &[f64], h0: &[f64], h: usize) -> (Vec<f64>, Vec<f64>) {
    let b = h0.len() / w.len() / h;
    let t = x.len() / b / w[0].4;
    let mut seq: Vec<Vec<Vec<f64>>> =
        (0..b).map(|i| (0..t).map(|s| x[(i * t + s) * w[0].4..][..w[0].4].to_vec()).collect()).collect();
    let mut hn = Vec::new();
    for (l, (w_ih, w_hh, b_ih, b_hh, _)) in w.iter().enumerate() {
        for (i, steps) in seq.iter_mut().enumerate() {
            let mut hs = h0[(l * b + i) * h..][..h].to_vec();
            for xt in steps.iter_mut() {
                let a = affine(w_ih, b_ih, xt);
                let r = affine(w_hh, b_hh, &hs);
                for j in 0..h {
                    let rg = sig(a[j] + r[j]);
                    let zg = sig(a[h + j] + r[h + j]);
                    let ng = (a[2 * h + j] + rg * r[2 * h + j]).tanh();
                    hs[j] = (1.0 - zg) * ng + zg * hs[j];
                }
                *xt = hs.clone();
            }
            hn.push(hs);
        }
    }
    (seq.concat().concat(), hn.concat())
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn close64(what: &str, ours: &[f32], reference: &[f64], tol: f64) {
    assert_eq!(ours.len(), reference.len(), "{what}: length");
    let d = ours.iter().zip(reference).map(|(&a, &b)| (a as f64 - b).abs()).fold(0.0, f64::max);
    assert!(d <= tol, "{what}: max |difference| {d:e} > {tol:e}");
}

#[test]
fn fixed_seed_sequences_follow_pytorchs_equations() {
    let device = Device::flex();
    let x = random(B * T * IN, 10);
    let h0 = random(L * B * H, 11);
    let c0 = random(L * B * H, 12);
    for dev in [device.clone(), device.clone().autodiff()] {
        let m = lstm(5, &dev);
        let w = weights64(&m.state_dict(), L);
        let (out, hn, cn) = lstm64(&w, &f64s(&x), &f64s(&h0), &f64s(&c0), H);
        let state = LstmState { h: tensor(h0.clone(), [L, B, H], &dev), c: tensor(c0.clone(), [L, B, H], &dev) };
        let (o, s) = m.forward(tensor(x.clone(), [B, T, IN], &dev), Some(state));
        close64("LSTM outputs", &values(o), &out, 1e-5);
        close64("LSTM h_n", &values(s.h), &hn, 1e-5);
        close64("LSTM c_n", &values(s.c), &cn, 1e-5);

        let m = gru(6, &dev);
        let w = weights64(&m.state_dict(), L);
        let (out, hn) = gru64(&w, &f64s(&x), &f64s(&h0), H);
        let (o, s) = m.forward(tensor(x.clone(), [B, T, IN], &dev), Some(tensor(h0.clone(), [L, B, H], &dev)));
        close64("GRU outputs", &values(o), &out, 1e-5);
        close64("GRU h_n", &values(s), &hn, 1e-5);
    }
}

/// Gradients of `sum(out * r1) + sum(h_n * r2) (+ sum(c_n * r3))` with respect to every
/// parameter, the input and the initial states, fused and unfused, against central differences
/// of the f64 reference.
#[test]
fn gradients_equal_finite_differences() {
    const B: usize = 2;
    const T: usize = 4;
    const IN: usize = 3;
    const H: usize = 4;
    let ad = Device::flex().autodiff();
    let x = random(B * T * IN, 20);
    let h0 = random(L * B * H, 21);
    let c0 = random(L * B * H, 22);
    let r1 = f64s(&random(B * T * H, 23));
    let r2 = f64s(&random(L * B * H, 24));
    let r3 = f64s(&random(L * B * H, 25));
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let eps = 1e-6;

    for cell in ["lstm", "gru"] {
        let config = RecurrentConfig::new(IN, H, L);
        let mut rng = ChaCha8Rng::seed_from_u64(30);
        let (lstm, gru) = if cell == "lstm" {
            (Some(config.init_lstm(&mut rng, &ad).unwrap()), None)
        } else {
            (None, Some(config.init_gru(&mut rng, &ad).unwrap()))
        };
        let sd = lstm.as_ref().map(|m| m.state_dict()).unwrap_or_else(|| gru.as_ref().unwrap().state_dict());
        // The f64 loss of the given parameter values, input and initial states.
        let loss64 = |sd: &[NamedTensor], x: &[f64], h0: &[f64], c0: &[f64]| -> f64 {
            let w = weights64(sd, L);
            if cell == "lstm" {
                let (o, hn, cn) = lstm64(&w, x, h0, c0, H);
                dot(&o, &r1) + dot(&hn, &r2) + dot(&cn, &r3)
            } else {
                let (o, hn) = gru64(&w, x, h0, H);
                dot(&o, &r1) + dot(&hn, &r2)
            }
        };
        let (x64, h064, c064) = (f64s(&x), f64s(&h0), f64s(&c0));
        // Central differences, f64 throughout (the f32 weights are perturbed in f64 by going
        // through an f64 copy of the state dict).
        let fd = |which: &str, k: usize| -> f64 {
            let mut plus = (sd.clone(), x64.clone(), h064.clone(), c064.clone());
            let mut minus = plus.clone();
            let perturb = |set: &mut (Vec<NamedTensor>, Vec<f64>, Vec<f64>, Vec<f64>), d: f64| -> f64 {
                match which {
                    "x" => set.1[k] += d,
                    "h0" => set.2[k] += d,
                    "c0" => set.3[k] += d,
                    _ => unreachable!(),
                }
                loss64(&set.0, &set.1, &set.2, &set.3)
            };
            (perturb(&mut plus, eps) - perturb(&mut minus, -eps)) / (2.0 * eps)
        };
        // Parameters: perturbing an f32 weight by 1e-6 in f32 loses precision, so the reference
        // takes f64 weights: a copy of the stack's with one entry moved.
        let fd_param = |name: &str, k: usize| -> f64 {
            let base = weights64(&sd, L);
            let eval = |d: f64| {
                let mut w = base.clone();
                let l: usize = name.rsplit('l').next().unwrap().parse().unwrap();
                let target = match name.split("_l").next().unwrap() {
                    "weight_ih" => &mut w[l].0,
                    "weight_hh" => &mut w[l].1,
                    "bias_ih" => &mut w[l].2,
                    _ => &mut w[l].3,
                };
                target[k] += d;
                if cell == "lstm" {
                    let (o, hn, cn) = lstm64(&w, &x64, &h064, &c064, H);
                    dot(&o, &r1) + dot(&hn, &r2) + dot(&cn, &r3)
                } else {
                    let (o, hn) = gru64(&w, &x64, &h064, H);
                    dot(&o, &r1) + dot(&hn, &r2)
                }
            };
            (eval(eps) - eval(-eps)) / (2.0 * eps)
        };

        let mut fused_grads: Vec<Vec<f32>> = Vec::new();
        for fused in [true, false] {
            let xt = tensor(x.clone(), [B, T, IN], &ad).require_grad();
            let h0t = tensor(h0.clone(), [L, B, H], &ad).require_grad();
            let c0t = tensor(c0.clone(), [L, B, H], &ad).require_grad();
            let r = |v: &[f64], shape: [usize; 3]| tensor(v.iter().map(|&x| x as f32).collect(), shape, &ad);
            let loss = if let Some(m) = &lstm {
                let state = LstmState { h: h0t.clone(), c: c0t.clone() };
                let (o, s) =
                    if fused { m.forward(xt.clone(), Some(state)) } else { m.forward_unfused(xt.clone(), Some(state)) };
                (o * r(&r1, [B, T, H])).sum() + (s.h * r(&r2, [L, B, H])).sum() + (s.c * r(&r3, [L, B, H])).sum()
            } else {
                let m = gru.as_ref().unwrap();
                let (o, s) = if fused {
                    m.forward(xt.clone(), Some(h0t.clone()))
                } else {
                    m.forward_unfused(xt.clone(), Some(h0t.clone()))
                };
                (o * r(&r1, [B, T, H])).sum() + (s * r(&r2, [L, B, H])).sum()
            };
            let grads = loss.backward();
            let mut all = Vec::new();
            let layers = lstm.as_ref().map(|m| &m.layers).unwrap_or_else(|| &gru.as_ref().unwrap().layers);
            for (l, layer) in layers.iter().enumerate() {
                for (name, g) in [
                    ("weight_ih", values(layer.weight_ih.val().grad(&grads).unwrap())),
                    ("weight_hh", values(layer.weight_hh.val().grad(&grads).unwrap())),
                    ("bias_ih", values(layer.bias_ih.val().grad(&grads).unwrap())),
                    ("bias_hh", values(layer.bias_hh.val().grad(&grads).unwrap())),
                ] {
                    let name = format!("{name}_l{l}");
                    for (k, &gk) in g.iter().enumerate() {
                        let num = fd_param(&name, k);
                        let tol = 1e-4 * (1.0 + num.abs());
                        assert!(
                            (gk as f64 - num).abs() <= tol,
                            "{cell} fused {fused}: d loss / d {name}[{k}] = {gk}, finite differences {num}"
                        );
                    }
                    all.push(g);
                }
            }
            let mut inputs = vec![("x", values(xt.grad(&grads).unwrap())), ("h0", values(h0t.grad(&grads).unwrap()))];
            if cell == "lstm" {
                inputs.push(("c0", values(c0t.grad(&grads).unwrap())));
            }
            for (which, g) in inputs {
                for (k, &gk) in g.iter().enumerate() {
                    let num = fd(which, k);
                    assert!(
                        (gk as f64 - num).abs() <= 1e-4 * (1.0 + num.abs()),
                        "{cell} fused {fused}: d loss / d {which}[{k}] = {gk}, finite differences {num}"
                    );
                }
                all.push(g);
            }
            if fused {
                fused_grads = all;
            } else {
                for (a, b) in fused_grads.iter().zip(&all) {
                    assert_close(&format!("{cell}: fused and unfused gradients"), a, b, 1e-5);
                }
            }
        }
    }
}

#[test]
fn same_seed_same_bytes_and_pytorch_names() {
    let device = Device::flex();
    let a = lstm(7, &device).state_dict();
    let b = lstm(7, &device).state_dict();
    assert_eq!(a, b);
    assert_ne!(a, lstm(8, &device).state_dict());
    let names: Vec<_> = a.iter().map(|t| (t.0.as_str(), t.1.clone())).collect();
    assert_eq!(
        names,
        [
            ("weight_ih_l0", vec![4 * H, IN]),
            ("weight_hh_l0", vec![4 * H, H]),
            ("bias_ih_l0", vec![4 * H]),
            ("bias_hh_l0", vec![4 * H]),
            ("weight_ih_l1", vec![4 * H, H]),
            ("weight_hh_l1", vec![4 * H, H]),
            ("bias_ih_l1", vec![4 * H]),
            ("bias_hh_l1", vec![4 * H]),
        ]
    );
    // PyTorch's initialisation range.
    let k = 1.0 / (H as f32).sqrt();
    assert!(a.iter().all(|t| t.2.iter().all(|v| v.abs() <= k)));
    // Parameter ids are the module order.
    let m = lstm(7, &device);
    let ids: Vec<_> =
        m.layers.iter().flat_map(|l| [l.weight_ih.id, l.weight_hh.id, l.bias_ih.id, l.bias_hh.id]).collect();
    let expected: Vec<_> = (0u64..8).map(burn::module::ParamId::from).collect();
    assert_eq!(ids, expected);
    let g = gru(7, &device).state_dict();
    assert_eq!(g[0].1, vec![3 * H, IN]);
    // Round trip through the state dict.
    assert_eq!(Gru::from_state_dict(&g, &device).unwrap().state_dict(), g);
}

#[test]
fn safetensors_export_is_readable_and_deterministic() {
    let device = Device::flex();
    let m = gru(9, &device);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (p1, p2) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
    m.export_safetensors(&p1).unwrap();
    gru(9, &device).export_safetensors(&p2).unwrap();
    let bytes = std::fs::read(&p1).unwrap();
    assert_eq!(bytes, std::fs::read(&p2).unwrap());
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    for (name, shape, v) in m.state_dict() {
        let entry = &header[&name];
        assert_eq!(entry["dtype"], "F32");
        assert_eq!(entry["shape"], serde_json::json!(shape));
        let (s, e) =
            (entry["data_offsets"][0].as_u64().unwrap() as usize, entry["data_offsets"][1].as_u64().unwrap() as usize);
        let read: Vec<f32> = data[s..e].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(read, v, "{name}");
    }
    // Written through `causarm_layout::atomic`: by way of `a.safetensors.tmp` (synced, renamed,
    // the directory synced), never over a neighbour that happens to be called `a.tmp`.
    let neighbour = dir.join("a.tmp");
    std::fs::write(&neighbour, b"someone else's file").unwrap();
    m.export_safetensors(&p1).unwrap();
    assert_eq!(std::fs::read(&neighbour).unwrap(), b"someone else's file");
    assert!(!dir.join("a.safetensors.tmp").exists());
    assert_eq!(std::fs::read(&p1).unwrap(), bytes);
}

#[test]
fn tanh_variants_match_burns_tanh() {
    // The approximation on a dense grid, against f64.
    let mut worst = 0.0f64;
    let mut x = -12.0f32;
    while x <= 12.0 {
        worst = worst.max((tanh_approx(x) as f64 - (x as f64).tanh()).abs());
        x += 1e-3;
    }
    assert!(worst < 3e-7, "tanh_approx is off by {worst:e}");

    let ad = Device::flex().autodiff();
    // Above the size at which the kernels split over threads, and a small one.
    for n in [37, 70_000] {
        let v: Vec<f32> = random(n, 40).iter().map(|x| 4.0 * x).collect();
        let w = random(n, 41);
        let run = |f: &dyn Fn(Tensor<2>) -> Tensor<2>| {
            let x = tensor(v.clone(), [1, n], &ad).require_grad();
            let y = f(x.clone());
            let loss = (y.clone() * tensor(w.clone(), [1, n], &ad)).sum();
            let g = x.grad(&loss.backward()).unwrap();
            (values(y), values(g))
        };
        let (y0, g0) = run(&|x| x.tanh());
        let (y1, g1) = run(&|x| fused_tanh(x));
        assert_eq!(y0, y1, "fused_tanh forward is Burn's bit for bit");
        assert_eq!(g0, g1, "fused_tanh backward is Burn's bit for bit");
        let (y2, g2) = run(&|x| fast_tanh(x));
        assert_close("fast_tanh forward", &y2, &y0, 3e-7);
        assert_close("fast_tanh backward", &g2, &g0, 1e-6);
        let (y3, g3) = run(&|x| sigmoid_tanh(x));
        assert_close("sigmoid_tanh forward", &y3, &y0, 1e-6);
        assert_close("sigmoid_tanh backward", &g3, &g0, 1e-6);
        // Without autodiff too.
        let plain = Device::flex();
        assert_eq!(values(fused_tanh(tensor(v.clone(), [1, n], &plain))), y0);
        assert_close("fast_tanh plain", &values(fast_tanh(tensor(v.clone(), [1, n], &plain))), &y0, 3e-7);
    }
}

/// Every layer's weight and bias gradients, in the order `weight_ih, weight_hh, bias_ih, bias_hh`.
fn layer_grads(layers: &[causarm_models::RecurrentLayer], grads: &burn::tensor::Gradients) -> Vec<Vec<f32>> {
    let mut all = Vec::new();
    for layer in layers {
        all.push(values(layer.weight_ih.val().grad(grads).unwrap()));
        all.push(values(layer.weight_hh.val().grad(grads).unwrap()));
        all.push(values(layer.bias_ih.val().grad(grads).unwrap()));
        all.push(values(layer.bias_hh.val().grad(grads).unwrap()));
    }
    all
}

/// Fused against unfused at a batch that splits over threads (20 rows: chunks of 16 and 4 on two
/// threads) with sizes off the kernels' blocks (9 units: panels of 32 padded, rows of 8 split):
/// outputs, final states and every gradient, the fused ones computed the way `fused_path` says.
/// Returns the fused runs' results.
fn fused_matches_unfused_at_batch_20(fused_path: RecurrentPath) -> Vec<Vec<Vec<f32>>> {
    const B: usize = 20;
    const T: usize = 6;
    const IN: usize = 5;
    const H: usize = 9;
    let ad = Device::flex().autodiff();
    let x = random(B * T * IN, 50);
    let h0 = random(L * B * H, 51);
    let c0 = random(L * B * H, 52);
    let r = random(B * T * H, 53);
    let mut fused_runs = Vec::new();
    for cell in ["lstm", "gru"] {
        let config = RecurrentConfig::new(IN, H, L);
        let mut runs: Vec<Vec<Vec<f32>>> = Vec::new();
        for path in [fused_path, RecurrentPath::Unfused] {
            let mut rng = ChaCha8Rng::seed_from_u64(54);
            let xt = tensor(x.clone(), [B, T, IN], &ad).require_grad();
            let h0t = tensor(h0.clone(), [L, B, H], &ad).require_grad();
            let c0t = tensor(c0.clone(), [L, B, H], &ad).require_grad();
            let rt = tensor(r.clone(), [B, T, H], &ad);
            let (loss, out, layers) = if cell == "lstm" {
                let m = config.init_lstm(&mut rng, &ad).unwrap();
                let state = Some(LstmState { h: h0t.clone(), c: c0t.clone() });
                let (o, s) = m.forward_with(xt.clone(), state, path);
                let loss = (o.clone() * rt).sum() + s.h.clone().sum() + s.c.clone().mul_scalar(0.5).sum();
                (loss, vec![values(o), values(s.h), values(s.c)], m.layers)
            } else {
                let m = config.init_gru(&mut rng, &ad).unwrap();
                let h = Some(h0t.clone());
                let (o, s) = m.forward_with(xt.clone(), h, path);
                let loss = (o.clone() * rt).sum() + s.clone().sum();
                (loss, vec![values(o), values(s)], m.layers)
            };
            let grads = loss.backward();
            let mut all = out;
            all.extend(layer_grads(&layers, &grads));
            all.push(values(xt.grad(&grads).unwrap()));
            all.push(values(h0t.grad(&grads).unwrap()));
            if cell == "lstm" {
                all.push(values(c0t.grad(&grads).unwrap()));
            }
            runs.push(all);
        }
        for (k, (a, b)) in runs[0].iter().zip(&runs[1]).enumerate() {
            let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            assert_close(&format!("{cell}: fused and unfused, result {k}"), a, b, 2e-5 * scale);
        }
        fused_runs.push(runs.swap_remove(0));
    }
    fused_runs
}

#[test]
fn fused_layers_match_unfused_ones_across_threads_and_kernels() {
    // Bit for bit the same on one thread and on three (the batch splits differently).
    let pool = |n: usize| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let one = pool(1).install(|| fused_matches_unfused_at_batch_20(RecurrentPath::Fused));
    let three = pool(3).install(|| fused_matches_unfused_at_batch_20(RecurrentPath::Fused));
    assert!(one == three, "results depend on the thread count");
    // The fallback a CPU without AVX-512 runs, chosen for these calls alone.
    fused_matches_unfused_at_batch_20(RecurrentPath::FusedPortable);
}

/// A repeated input (the trajectory model's `[s(0), s(T)]` at every step) against the same input
/// repeated into a sequence, on each fused kernel and unfused, on one thread and on three: the
/// outputs and final states bit for bit, every gradient (the input's too) to rounding, and the
/// repeated runs' results the same on any thread count.
#[test]
fn a_repeated_input_is_the_repeated_sequence() {
    const B: usize = 20;
    const T: usize = 7;
    const IN: usize = 5;
    const H: usize = 9;
    let ad = Device::flex().autodiff();
    let x = random(B * IN, 60);
    let r = random(B * T * H, 61);
    let run = |cell: &str, path: RecurrentPath, repeated: bool| -> Vec<Vec<f32>> {
        let config = RecurrentConfig::new(IN, H, L);
        let mut rng = ChaCha8Rng::seed_from_u64(62);
        let xt = tensor(x.clone(), [B, IN], &ad).require_grad();
        let seq = || xt.clone().unsqueeze_dim::<3>(1).repeat_dim(1, T);
        let rt = tensor(r.clone(), [B, T, H], &ad);
        let (loss, out, layers) = if cell == "lstm" {
            let m = config.init_lstm(&mut rng, &ad).unwrap();
            let (o, s) = if repeated {
                m.forward_repeated_with(xt.clone(), T, None, path)
            } else {
                m.forward_with(seq(), None, path)
            };
            let loss = (o.clone() * rt).sum() + s.c.clone().mul_scalar(0.5).sum();
            (loss, vec![values(o), values(s.h), values(s.c)], m.layers)
        } else {
            let m = config.init_gru(&mut rng, &ad).unwrap();
            let (o, s) = if repeated {
                m.forward_repeated_with(xt.clone(), T, None, path)
            } else {
                m.forward_with(seq(), None, path)
            };
            let loss = (o.clone() * rt).sum() + s.clone().sum();
            (loss, vec![values(o), values(s)], m.layers)
        };
        let grads = loss.backward();
        let mut all = out;
        all.extend(layer_grads(&layers, &grads));
        all.push(values(xt.grad(&grads).unwrap()));
        all
    };
    let pool = |n: usize| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    for cell in ["lstm", "gru"] {
        let outputs = if cell == "lstm" { 3 } else { 2 };
        for path in [RecurrentPath::Fused, RecurrentPath::FusedPortable, RecurrentPath::Unfused] {
            let once = pool(1).install(|| run(cell, path, true));
            let each = pool(1).install(|| run(cell, path, false));
            assert_eq!(once.len(), each.len());
            for (k, (a, b)) in once.iter().zip(&each).enumerate() {
                if k < outputs {
                    assert!(a == b, "{cell} {path:?}: output {k} differs from the repeated sequence's");
                } else {
                    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
                    assert_close(&format!("{cell} {path:?}: gradient {k}"), a, b, 1e-5 * scale);
                }
            }
            let three = pool(3).install(|| run(cell, path, true));
            assert!(once == three, "{cell} {path:?}: a repeated input's results depend on the thread count");
        }
    }
}
