//! The lens's blur: a separable Gaussian.

/// In-place separable Gaussian blur (clamped borders), kernel out to 3 sigma.
pub fn gaussian_blur(data: &mut [f32], width: usize, height: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as usize;
    let kernel: Vec<f32> = {
        let raw: Vec<f64> = (0..=2 * radius)
            .map(|i| (-((i as f64 - radius as f64).powi(2)) / (2.0 * sigma * sigma)).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        raw.iter().map(|v| (v / sum) as f32).collect()
    };
    // One line at a time through a padded copy (the border value repeated), so the inner loop has no
    // bounds clamping.
    let blur_line = |line: &[f32], padded: &mut Vec<f32>, out: &mut [f32]| {
        let n = line.len();
        padded.clear();
        padded.extend(std::iter::repeat_n(line[0], radius));
        padded.extend_from_slice(line);
        padded.extend(std::iter::repeat_n(line[n - 1], radius));
        for (x, o) in out.iter_mut().enumerate() {
            *o = padded[x..x + kernel.len()].iter().zip(&kernel).map(|(a, b)| a * b).sum();
        }
    };
    let mut padded = Vec::with_capacity(width + 2 * radius);
    let mut out = vec![0.0f32; width];
    for y in 0..height {
        let row = &mut data[y * width..(y + 1) * width];
        blur_line(row, &mut padded, &mut out[..width]);
        row.copy_from_slice(&out[..width]);
    }
    // Columns: whole rows at a time (cache-friendly and vectorisable), borders clamped.
    let source = data.to_vec();
    for y in 0..height {
        let row = &mut data[y * width..(y + 1) * width];
        row.fill(0.0);
        for (j, w) in kernel.iter().enumerate() {
            let sy = (y + j).saturating_sub(radius).min(height - 1);
            let src = &source[sy * width..(sy + 1) * width];
            for (o, v) in row.iter_mut().zip(src) {
                *o += w * v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_the_mean_and_spreads_a_point() {
        let (w, h) = (21, 21);
        let mut data = vec![0.0f32; w * h];
        data[10 * w + 10] = 1.0;
        gaussian_blur(&mut data, w, h, 1.5);
        let sum: f32 = data.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        let var_x: f64 = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f64::from(data[y * w + x]) * (x as f64 - 10.0).powi(2))
            .sum();
        assert!((var_x - 2.25).abs() < 0.01, "{var_x}");
    }
}
