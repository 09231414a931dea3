//! Order statistics of samples. Three conventions are in use, each where its callers were measured with it:
//! linear interpolation between order statistics (numpy's default) for reported figures, the nearest rank
//! for the detector's levels, and the midpoint median for cross-validation criteria. And Pearson's
//! correlation of two series.

/// Quantile `q` in [0, 1] of sorted, non-empty `values` with linear interpolation (numpy's default).
pub fn quantile_linear(values: &[f64], q: f64) -> f64 {
    let position = q * (values.len() - 1) as f64;
    let below = position.floor() as usize;
    let above = (below + 1).min(values.len() - 1);
    let weight = position - below as f64;
    values[below] * (1.0 - weight) + values[above] * weight
}

/// The `q` quantile (nearest rank) of `values`, which it reorders (a selection, not a sort); `None` if empty.
pub fn quantile_nearest_rank(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let rank = (((values.len() - 1) as f64 * q + 0.5) as usize).min(values.len() - 1);
    Some(*values.select_nth_unstable_by(rank, f64::total_cmp).1)
}

/// The median of `values`, which it sorts: the mean of the two middle values for an even count, NaN for
/// none.
pub fn median_midpoint(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) }
}

/// Pearson's correlation of two series (over their common length), 0 where either is constant.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n.max(1) as f64;
    let (a, b) = (&a[..n], &b[..n]);
    let (ma, mb) = (mean(a), mean(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa > 0.0 && sbb > 0.0 { sab / (saa * sbb).sqrt() } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_of_lines_and_of_a_constant() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!((pearson(&x, &[3.0, 5.0, 7.0, 9.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&x, &[2.0, 1.0, 0.0, -1.0]) + 1.0).abs() < 1e-12);
        // numpy.corrcoef([1, 2, 3, 4], [1, 3, 2, 4])[0, 1] = 0.8.
        assert!((pearson(&x, &[1.0, 3.0, 2.0, 4.0]) - 0.8).abs() < 1e-12);
        assert_eq!(pearson(&x, &[5.0; 4]), 0.0);
    }

    #[test]
    fn the_three_conventions_on_small_samples() {
        // numpy.quantile([1, 2, 3, 4], 0.25) = 1.75.
        assert_eq!(quantile_linear(&[1.0, 2.0, 3.0, 4.0], 0.25), 1.75);
        assert_eq!(quantile_linear(&[5.0], 0.9), 5.0);
        assert_eq!(quantile_nearest_rank(&mut [4.0, 1.0, 3.0, 2.0], 0.25), Some(2.0));
        assert_eq!(quantile_nearest_rank(&mut [], 0.5), None);
        assert_eq!(median_midpoint(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median_midpoint(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median_midpoint(&mut []).is_nan());
    }
}
