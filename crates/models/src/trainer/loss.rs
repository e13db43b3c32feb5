//! The training loss: Eq. 4.2, the mean over heads of each head's MSE, each MSE's value summed in
//! one order on every CPU (that of Burn flex's `sum` on AVX-512) and its gradient flex's own.

use burn::tensor::{Tensor, TensorData};

/// Eq. 4.2: the mean over heads of each head's MSE (over every element of its output).
pub(crate) fn mean_head_mse<const D: usize>(outputs: Vec<Tensor<D>>, targets: Vec<Tensor<D>>) -> Tensor<1> {
    debug_assert_eq!(outputs.len(), targets.len());
    let heads = outputs.len() as f32;
    let mut loss: Option<Tensor<1>> = None;
    for (out, target) in outputs.into_iter().zip(targets) {
        let d = out - target;
        let mse = mean_of_squares(d);
        loss = Some(match loss {
            None => mse,
            Some(l) => l + mse,
        });
    }
    loss.expect("at least one head").div_scalar(heads)
}

/// `(d * d).mean()`, its value summed in one order on every CPU: the order of Burn flex's `sum` on
/// a CPU with AVX-512 ([`sum_in_avx512_order`]), where the pinned fingerprints were recorded.
/// Flex's own `sum` picks its vector width by CPU at run time (16 lanes with AVX-512, 8 with
/// AVX2), so without this the training losses (not the gradients: those of a mean do not depend
/// on how it is summed) would differ in their last bits from one CPU to another. The gradient is
/// flex's own `mean`'s, bit for bit: the result is `(m - m) + v` for flex's mean `m`, tracked, and
/// the sum `v` in that order, untracked. Off flex, for a non-contiguous tensor, or for a sum that
/// is not finite, flex's (or the backend's) own mean.
fn mean_of_squares<const D: usize>(d: Tensor<D>) -> Tensor<1> {
    let sq = d.clone() * d;
    let mean = sq.clone().mean();
    let Some(v) = mean_in_avx512_order(&sq) else { return mean };
    let v = Tensor::<1>::from_data(TensorData::new(vec![v], [1]), &mean.device());
    mean.clone() - mean.detach() + v
}

/// The mean of `x`'s values as flex computes it on AVX-512, where `x` is an f32 flex tensor
/// (plain or under autodiff) of contiguous values whose sum is finite.
fn mean_in_avx512_order<const D: usize>(x: &Tensor<D>) -> Option<f32> {
    use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
    use burn::backend::{Autodiff, Flex};
    use burn::tensor::DType;
    if x.dtype() != DType::F32 {
        return None;
    }
    let v = if let Ok(p) = x.clone().try_into_primitive::<Flex>() {
        p.as_slice::<f32>().and_then(|s| Some(sum_in_avx512_order(s)? / s.len() as f32))
    } else if let Ok(ad) = x.clone().try_into_primitive::<Autodiff<Flex, NoCheckpointing>>() {
        ad.primitive().as_slice::<f32>().and_then(|s| Some(sum_in_avx512_order(s)? / s.len() as f32))
    } else {
        None
    };
    v.filter(|v| v.is_finite())
}

/// Values from which flex sums over the rayon pool (an order that depends on the thread count).
const FLEX_PARALLEL_SUM: usize = 4 * 1024 * 1024;

/// The sum of `xs` in the order of Burn flex 0.22's f32 `sum` on AVX-512 (macerator's 16-lane
/// `sum_body`): eight accumulators of 16 lanes over blocks of 128 values, added as
/// `((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))`; then the remaining whole vectors of 16
/// into that, one at a time; the 16 lanes reduced by halves (`_mm512_reduce_add_ps`: 8, 4, then
/// `(l0 + l2) + (l1 + l3)`), and the remaining values, summed in order, added last. `None` from
/// [`FLEX_PARALLEL_SUM`] values on, which flex sums in parallel. Written lane by lane, so the
/// compiler may vectorise it (no sum is reordered).
fn sum_in_avx512_order(mut xs: &[f32]) -> Option<f32> {
    const LANES: usize = 16;
    if xs.len() >= FLEX_PARALLEL_SUM {
        return None;
    }
    let add = |a: [f32; LANES], b: &[f32]| -> [f32; LANES] { std::array::from_fn(|l| a[l] + b[l]) };
    let mut acc = [[0.0f32; LANES]; 8];
    while xs.len() >= 8 * LANES {
        for (j, a) in acc.iter_mut().enumerate() {
            *a = add(*a, &xs[j * LANES..]);
        }
        xs = &xs[8 * LANES..];
    }
    let pair = |a: [f32; LANES], b: [f32; LANES]| add(a, &b);
    let mut sum =
        pair(pair(pair(acc[0], acc[1]), pair(acc[2], acc[3])), pair(pair(acc[4], acc[5]), pair(acc[6], acc[7])));
    while xs.len() >= LANES {
        sum = add(sum, xs);
        xs = &xs[LANES..];
    }
    let h8: [f32; 8] = std::array::from_fn(|l| sum[l] + sum[l + 8]);
    let h4: [f32; 4] = std::array::from_fn(|l| h8[l] + h8[l + 4]);
    let reduced = (h4[0] + h4[2]) + (h4[1] + h4[3]);
    Some(reduced + xs.iter().copied().sum::<f32>())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flex_avx512() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            has!("avx512f") && has!("avx512bw") && has!("avx512cd") && has!("avx512dq") && has!("avx512vl")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    fn values(n: usize) -> Vec<f32> {
        (0..n as u32).map(|i| (i.wrapping_mul(0x9e37_79b9) >> 8) as f32 / (1u32 << 20) as f32).collect()
    }

    /// On a CPU where flex sums 16 lanes at a time, its `sum` and ours give the same bits, for
    /// every length across the blocks of 128, the vectors of 16 and the tail. Elsewhere flex sums
    /// in another order and only ours runs (the test says so).
    #[test]
    fn the_avx512_order_is_flex_s_on_avx512() {
        let device = crate::default_device();
        let lengths: Vec<usize> = (0..=300).chain([1000, 4095, 65_537, 300_001]).collect();
        if !flex_avx512() {
            eprintln!(
                "the_avx512_order_is_flex_s_on_avx512: SKIPPED the comparison with flex (this CPU has no \
                 AVX-512F/BW/CD/DQ/VL, so flex sums 8 or fewer lanes at a time)"
            );
        }
        for n in lengths {
            let xs = values(n);
            let ours = sum_in_avx512_order(&xs).unwrap();
            assert!(ours.is_finite() || n == 0);
            if flex_avx512() {
                let t = Tensor::<1>::from_data(TensorData::new(xs, [n]), &device);
                let flex: f32 = t.sum().into_scalar();
                assert_eq!(ours.to_bits(), flex.to_bits(), "{n} values: ours {ours}, flex {flex}");
            }
        }
        assert_eq!(sum_in_avx512_order(&vec![0.0; FLEX_PARALLEL_SUM]), None);
    }

    /// The MSE of a head: its value is the sum in the AVX-512 order over the count, on any CPU;
    /// its gradient is that of flex's `(d * d).mean()`, bit for bit.
    #[test]
    fn the_mse_has_the_avx512_order_value_and_flex_s_gradient() {
        let device = crate::default_device().autodiff();
        for n in [1usize, 7, 100, 129, 333] {
            let x: Vec<f32> = values(n).iter().map(|v| v - 1.5).collect();
            let leaf = || Tensor::<2>::from_data(TensorData::new(x.clone(), [n, 1]), &device).require_grad();
            let (a, b) = (leaf(), leaf());
            let ours = mean_of_squares(a.clone());
            let flex = (b.clone() * b.clone()).mean();
            let sq: Vec<f32> = x.iter().map(|v| v * v).collect();
            let want = sum_in_avx512_order(&sq).unwrap() / n as f32;
            assert_eq!(ours.clone().into_scalar::<f32>().to_bits(), want.to_bits(), "{n}");
            let (ga, gb) = (ours.backward(), flex.backward());
            let bits = |g: Tensor<2>| -> Vec<u32> {
                g.into_data().try_to_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
            };
            let (ga, gb) = (a.grad(&ga).expect("a gradient"), b.grad(&gb).expect("a gradient"));
            assert_eq!(bits(ga), bits(gb), "{n}: the gradients differ");
        }
    }
}
