use causarm_explain::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
fn layer(rng: &mut ChaCha8Rng, i: usize, o: usize, act: Activation) -> DenseLayer {
    let a = (6.0 / (i + o) as f64).sqrt();
    DenseLayer::new(i, o, (0..i * o).map(|_| rng.random_range(-a..a)).collect(), vec![0.0; o], act).unwrap()
}
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).cloned().unwrap_or_default();
    let block: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let trunk: Vec<usize> = if which.contains("wide") { vec![256, 256] } else { vec![50] };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut layers = vec![]; let mut w = 31;
    for &t in &trunk { layers.push(layer(&mut rng, w, t, Activation::Tanh)); w = t; }
    let heads = [3,3,3,7,3,3,1].iter().map(|&k| vec![layer(&mut rng, w, 20, Activation::Tanh), layer(&mut rng, 20, k, Activation::Identity)]).collect();
    let chain = DenseChain::trunk_with_heads(layers, heads).unwrap();
    let data = |n: usize, s: u64| { let mut r = ChaCha8Rng::seed_from_u64(s); Matrix::new(n, 31, (0..n*31).map(|_| r.random_range(-1.0..1.0)).collect()).unwrap() };
    let rows = data(if which.contains("wide") { 40 } else { 200 }, 3);
    if which.starts_with("deep") {
        let bg = data(1000, 7);
        let mut e = DeepExplainer::new(&chain, &bg).unwrap();
        if block > 0 { e = e.with_block_rows(block); }
        let t = Instant::now();
        let p = e.explain(&rows).unwrap();
        println!("deep {which} block {block}: {:.3} s ({})", t.elapsed().as_secs_f64(), p.efficiency_gap());
    } else {
        let bg = data(100, 7);
        let rows = data(40, 3);
        let t = Instant::now();
        let p = KernelExplainer::new(&chain, &bg).unwrap().explain(&rows, &KernelOptions::default()).unwrap();
        println!("kernel 40 rows: {:.3} s ({})", t.elapsed().as_secs_f64(), p.efficiency_gap());
    }
}
