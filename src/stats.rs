//! Statistics over realisations, shared by every layer that reports a mean (the bottom
//! layer: imports nothing from the crate).

/// Mean and standard deviation (sample, n − 1; 0 for one value) of `v`, in `v`'s unit.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}
