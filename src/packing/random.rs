//! The `random` protocol: random sequential addition (RSA) of centres with a minimum
//! distance d_min, uniform in the box.

use crate::dim::{self, Vector};
use crate::error::{DemError, Result};
use rand::RngExt;

/// Places `n` centres uniformly in `[0, size)` with pairwise distance ≥ `d_min_r0`·`r0`.
pub fn place<const D: usize>(
    n: usize,
    size: Vector<D>,
    r0: f64,
    d_min_r0: f64,
    theta: f64,
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vector<D>>> {
    if !(d_min_r0.is_finite() && d_min_r0 > 0.0) {
        return Err(DemError::invalid(
            "d_min",
            d_min_r0,
            "a positive distance in units of R0 (e.g. 1.0)",
        ));
    }
    // Coverage of the exclusion spheres of diameter d_min, against the RSA jamming limit.
    let coverage = theta * (0.5 * d_min_r0).powi(D as i32);
    let limit = dim::rsa_jamming_limit::<D>();
    if coverage > 0.95 * limit {
        let max_theta = 0.95 * limit / (0.5 * d_min_r0).powi(D as i32);
        return Err(DemError::Packing(format!(
            "theta = {theta} with d_min = {d_min_r0} R0 needs an exclusion coverage of {coverage:.3}, above what random sequential addition reaches ({limit} in {D}D). Use theta <= {max_theta:.3} or a smaller d_min."
        )));
    }
    let d_min = d_min_r0 * r0;
    let dims: [usize; D] = std::array::from_fn(|k| ((size[k] / d_min).floor() as usize).max(1));
    let cell = Vector::<D>::from_fn(|k, _| size[k] / dims[k] as f64);
    let total: usize = dims.iter().product();
    if total > 400_000_000 {
        return Err(DemError::Packing(format!(
            "the box needs {total} cells of side d_min; too many"
        )));
    }
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); total];
    let mut x: Vec<Vector<D>> = Vec::with_capacity(n);
    let d2 = d_min * d_min;
    let max_attempts = 1000 * n as u64 + 100_000;
    let mut attempts = 0u64;
    let cell_of = |p: &Vector<D>| -> [usize; D] {
        std::array::from_fn(|k| ((p[k] / cell[k]) as usize).min(dims[k] - 1))
    };
    let index = |c: &[usize; D]| -> usize {
        let mut idx = 0;
        for k in 0..D {
            idx = idx * dims[k] + c[k];
        }
        idx
    };
    while x.len() < n {
        attempts += 1;
        if attempts > max_attempts {
            return Err(DemError::Packing(format!(
                "placed only {} of {n} particles after {max_attempts} attempts (theta = {theta}, d_min = {d_min_r0} R0); lower theta or d_min",
                x.len()
            )));
        }
        let p = Vector::<D>::from_fn(|k, _| rng.random_range(0.0..size[k]));
        let c = cell_of(&p);
        let mut ok = true;
        'search: for m in 0..3usize.pow(D as u32) {
            let mut cc = [0usize; D];
            let mut r = m;
            for k in 0..D {
                let o = (r % 3) as isize - 1;
                r /= 3;
                let v = c[k] as isize + o;
                if v < 0 || v >= dims[k] as isize {
                    continue 'search;
                }
                cc[k] = v as usize;
            }
            for &j in &grid[index(&cc)] {
                if (x[j as usize] - p).norm_squared() < d2 {
                    ok = false;
                    break 'search;
                }
            }
        }
        if ok {
            grid[index(&c)].push(x.len() as u32);
            x.push(p);
        }
    }
    Ok(x)
}
