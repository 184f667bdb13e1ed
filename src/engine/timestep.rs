//! The time step: bounds on the network's highest frequency, at rest and at the current
//! positions, and the default step they give.

use super::system::System;

impl<const D: usize> System<D> {
    /// Smallest rest length among all bonds (m), or 2R0 if there are none.
    pub fn min_d0(&self) -> f64 {
        self.network
            .bonds
            .iter()
            .map(|b| b.d0)
            .fold(2.0 * self.params.r0, f64::min)
    }

    /// Highest angular frequency of the bonded network (rad/s), bounded by Gershgorin's
    /// theorem: ω_max² ≤ max_i (2/m_i)·Σ_j k_ij, with k_ij = 2βR0 + 72αR0³/d0² the pair
    /// stiffness at rest (MODEL.md). Never-bonded contacts count as one pair at 2R0.
    pub fn max_frequency(&self) -> f64 {
        let p = &self.params;
        let mut w2: f64 = 0.0;
        for i in 0..self.len() {
            if self.inv_mass[i] == 0.0 {
                continue;
            }
            let net = &self.network;
            let ksum: f64 = net.code[net.row(i)]
                .iter()
                .map(|&c| p.max_pair_stiffness(net.bd0[(c >> 1) as usize]))
                .sum::<f64>()
                .max(p.max_pair_stiffness(2.0 * p.r0))
                + if self.angles.is_empty() {
                    0.0
                } else {
                    self.angles.stiffness_bound(i, net, self.kernel.k_angle)
                };
            w2 = w2.max(2.0 * ksum * self.inv_mass[i]);
        }
        w2.sqrt()
    }

    /// Like [`System::max_frequency`], but with each pair's tangent stiffness at the
    /// current positions (rad/s): compressed pairs stiffen steeply (the repulsion's
    /// curvature grows as (d0/d)¹⁴), which the bound at rest misses. Pairs closer than
    /// (1 + `margin`)·d0 count their repulsion, evaluated at (1 − `margin`)·min(d, d0), so
    /// the bound still holds after every pair has moved a relative `margin`. A relaxation
    /// takes its largest step from it (see `loading`).
    pub fn current_max_frequency(&self, margin: f64) -> f64 {
        self.current_max_frequency_of(margin, 0..self.len())
    }

    /// [`System::current_max_frequency`] over the particles `of` only (rad/s): under a
    /// domain decomposition, a rank's own chunks, whose contact rows it holds.
    pub fn current_max_frequency_of(&self, margin: f64, of: std::ops::Range<usize>) -> f64 {
        let p = self.params;
        let ks = 2.0 * p.beta * p.r0;
        let a3 = p.alpha * p.r0.powi(3);
        let lam = p.options.repulsion_onset;
        let rep = |d: f64, d0: f64| {
            if d >= d0 * (1.0 + margin) {
                return 0.0;
            }
            let q = d0 / (d.min(d0) * (1.0 - margin));
            let q2 = q * q;
            let q8 = q2 * q2 * q2 * q2;
            (a3 / (d0 * d0)) * (156.0 * q8 * q2 * q2 * q2 - 84.0 * q8).max(72.0)
        };
        let (net, con, x, im) = (&self.network, &self.contacts, &self.x, &self.inv_mass);
        let repulsion = self.interactions.repulsion;
        // Before the first force evaluation the contact list is empty (not yet built).
        let contacts = repulsion && con.row_start.len() > x.len();
        let cd0 = 2.0 * p.r0;
        let (angles, k_angle) = (&self.angles, self.kernel.k_angle);
        let w2 = super::par::par_max(of.len(), |i| {
            let i = of.start + i;
            if im[i] == 0.0 {
                return 0.0;
            }
            let mut k = 0.0;
            for (e, &j) in net.row(i).zip(&net.nbr[net.row(i)]) {
                let b = (net.code[e] >> 1) as usize;
                let d = (x[j as usize] - x[i]).norm();
                k += ks * net.bspring[b]
                    + if repulsion {
                        rep(d, lam * net.bd0[b])
                    } else {
                        0.0
                    };
            }
            if contacts {
                for &j in &con.neighbours[con.row(i)] {
                    k += rep((x[j as usize] - x[i]).norm(), cd0);
                }
            }
            if !angles.is_empty() {
                k += angles.stiffness_bound(i, net, k_angle);
            }
            2.0 * k * im[i]
        });
        w2.sqrt()
    }

    /// The default time step (s): `c`·2π/ω_max with ω_max from [`System::max_frequency`].
    /// `c` = [`super::DEFAULT_DT_FACTOR`] keeps the energy error of an elastic run near 10⁻³.
    pub fn default_dt(&self, c: f64) -> f64 {
        c * 2.0 * std::f64::consts::PI / self.max_frequency()
    }
}
