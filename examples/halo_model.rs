//! The halo of a spatial domain decomposition, counted on a real packing: the packing is
//! cut into k^D cubic domains (k = 2 … 6) and each domain's ghosts are counted, the
//! particles of other domains within the interaction reach r_c = 2R0 + skin (0.3 R0) of
//! one of its own (what a domain must receive every step), with the bonds that cross a
//! domain face. The counts are compared with the continuum estimate of a cube of side L
//! holding n particles at number density ρ, n_ghost = ρ·((L + 2 r_c)^D − L^D), which
//! the communication model of docs/performance.md uses.
//!
//! ```sh
//! cargo run --release --example halo_model -- 3 60000 1.5    # D, N, Θ (random protocol)
//! ```
//! Prints one CSV row per k.

use dem_fit::dim::Vector;
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};
use std::collections::HashMap;

fn run<const D: usize>(n: usize, theta: f64) -> dem_fit::Result<()> {
    let shape = Shape::sized_box(Vector::<D>::repeat(1.0));
    let spec = PackingSpec {
        theta,
        protocol: Protocol::Random { d_min_r0: 1.0 },
        seed: 1,
    };
    let p = Packing::<D>::generate(&shape, n, &spec)?;
    let rc = 2.3 * p.r0;
    let np = p.len();
    let rho = np as f64; // in a unit box
    // Cells of side r_c: every pair within r_c is in neighbouring cells.
    let cells = (1.0 / rc).floor().max(1.0) as i64;
    let cell_of = |x: &Vector<D>| -> [i64; 3] {
        let mut c = [0i64; 3];
        for k in 0..D {
            c[k] = ((x[k] * cells as f64) as i64).clamp(0, cells - 1);
        }
        c
    };
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, x) in p.x.iter().enumerate() {
        grid.entry(cell_of(x)).or_default().push(i as u32);
    }
    println!(
        "dim,n,theta,domains,n_per_domain,ghosts_per_domain,ghost_fraction,continuum_ghosts,crossing_bonds_per_domain"
    );
    for k in 2..=6usize {
        let dom_of = |x: &Vector<D>| -> usize {
            let mut d = 0;
            for a in 0..D {
                d = d * k + ((x[a] * k as f64) as usize).min(k - 1);
            }
            d
        };
        let dom: Vec<usize> = p.x.iter().map(dom_of).collect();
        let nd = k.pow(D as u32);
        let mut ghost = vec![vec![false; np]; nd];
        let offsets: Vec<[i64; 3]> = (0..3i64.pow(D as u32))
            .map(|m| {
                let mut o = [0i64; 3];
                let mut m = m;
                for c in o.iter_mut().take(D) {
                    *c = m % 3 - 1;
                    m /= 3;
                }
                o
            })
            .collect();
        for (i, x) in p.x.iter().enumerate() {
            let c = cell_of(x);
            for o in &offsets {
                let key = [c[0] + o[0], c[1] + o[1], c[2] + o[2]];
                let Some(js) = grid.get(&key) else { continue };
                for &j in js {
                    let j = j as usize;
                    if dom[j] != dom[i] && (p.x[j] - x).norm() < rc {
                        ghost[dom[i]][j] = true;
                    }
                }
            }
        }
        let ghosts: usize = ghost.iter().map(|g| g.iter().filter(|&&b| b).count()).sum();
        let crossing = p
            .network
            .bonds
            .iter()
            .filter(|b| dom[b.i as usize] != dom[b.j as usize])
            .count();
        let per = np as f64 / nd as f64;
        let l = 1.0 / k as f64;
        let continuum = rho * ((l + 2.0 * rc).powi(D as i32) - l.powi(D as i32));
        // A domain at the box's surface has neighbours on fewer sides: the continuum
        // cube's count is for an interior domain; scale by the interior faces' share.
        let interior = (k as f64 - 1.0) / k as f64;
        println!(
            "{D},{np},{theta},{nd},{per:.0},{:.0},{:.4},{:.0},{:.0}",
            ghosts as f64 / nd as f64,
            ghosts as f64 / np as f64,
            continuum * interior,
            2.0 * crossing as f64 / nd as f64,
        );
    }
    Ok(())
}

fn main() -> dem_fit::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let dim: usize = a.first().and_then(|s| s.parse().ok()).unwrap_or(3);
    let n: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(60_000);
    let theta: f64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.5);
    match dim {
        2 => run::<2>(n, theta),
        _ => run::<3>(n, theta),
    }
}
