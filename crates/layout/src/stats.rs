//! Summary statistics shared by the crates' reports.

/// The mean and the population standard deviation (divisor `n`) of `values`, summed in order;
/// `(NaN, NaN)` for no values.
///
/// ```
/// let (m, s) = causarm_layout::stats::mean_std(&[1.0, 3.0]);
/// assert_eq!((m, s), (2.0, 1.0));
/// ```
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt())
}
