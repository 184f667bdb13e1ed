//! Stage 1 of the calibration: the charted reachable region.
//!
//! `dem-fit reach --dim 2 --out fits` charts the scale-free ratios over the packing Θ,
//! α/β and γ (fits/reach-2d.csv). The chart is bundled into the binary, so the first
//! stage costs no simulation: every charted point is scored with the closed-form stress
//! scale, and the best one starts the optimiser. The chart also gives the reachable range
//! of each ratio, which is how an out-of-reach target is explained.

use super::objective::{Scaled, Weights, scale};
use crate::error::{DemError, Result};
use crate::packing::{DEFAULT_RADIUS_RATIO, Protocol};

/// The bundled 2D chart of relaxed packings (N = 800, 8 seeds per point).
pub const CHART_2D: &str = include_str!("../../fits/reach-2d.csv");
/// The bundled 2D chart of bidisperse packings (radius ratio 1.4, N = 800, 8 seeds per
/// point).
pub const CHART_2D_BIDISPERSE: &str = include_str!("../../fits/reach-2d-bidisperse.csv");
/// The bundled 3D chart of bidisperse packings (radius ratio 1.4, N = 800, 8 seeds per
/// point).
pub const CHART_3D_BIDISPERSE: &str = include_str!("../../fits/reach-3d-bidisperse.csv");

/// The bundled chart of a dimension and protocol and its name; an error for a pair
/// without one.
pub fn bundled(dim: usize, protocol: Protocol) -> Result<(&'static str, &'static str)> {
    let bidisperse = matches!(protocol, Protocol::Bidisperse { radius_ratio } if radius_ratio == DEFAULT_RADIUS_RATIO);
    match (dim, protocol) {
        (2, Protocol::Relaxed) => Ok((CHART_2D, "fits/reach-2d.csv (bundled)")),
        (2, _) if bidisperse => Ok((
            CHART_2D_BIDISPERSE,
            "fits/reach-2d-bidisperse.csv (bundled)",
        )),
        (3, _) if bidisperse => Ok((
            CHART_3D_BIDISPERSE,
            "fits/reach-3d-bidisperse.csv (bundled)",
        )),
        (d, p) => Err(DemError::invalid(
            "packing",
            format!("{p:?} in {d}D"),
            format!(
                "a protocol with a bundled chart: relaxed (2D) or bidisperse with radius ratio {DEFAULT_RADIUS_RATIO} (2D, 3D)"
            ),
        )),
    }
}

/// One charted point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChartPoint {
    /// Packing fraction Θ.
    pub theta: f64,
    /// α/β.
    pub alpha_over_beta: f64,
    /// γ.
    pub gamma: f64,
    /// Predictions per unit β: E_t/β, E_c/β, σt/β, σc/β.
    pub per_beta: [f64; 4],
}

impl ChartPoint {
    /// σt/E_c, σc/E_c, σc/σt and E_c/E_t: the ratios a material must match.
    pub fn ratios(&self) -> [f64; 4] {
        let [et, ec, st, sc] = self.per_beta;
        [st / ec, sc / ec, sc / st, ec / et]
    }
}

/// The columns of a chart (`dem-fit reach`'s reach.csv); a chart needs the first eight.
pub const CHART_COLUMNS: [&str; 16] = [
    "theta",
    "alpha_over_beta",
    "gamma",
    "rigid",
    "e_t_over_beta",
    "e_c_over_beta",
    "st_over_ec",
    "sc_over_ec",
    "sc_over_st",
    "seeds",
    "e_c_rsem",
    "st_rsem",
    "sc_rsem",
    "repulsion_onset",
    "tensile_strain",
    "angle_stiffness",
];

/// Parses a chart in the format of `dem-fit reach` (header
/// `theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec,...`);
/// points that were not rigid are dropped.
pub fn parse(csv: &str, name: &str) -> Result<Vec<ChartPoint>> {
    let bad = |line: usize, msg: &str| DemError::Parse {
        path: name.to_string(),
        message: format!("line {line}: {msg}"),
    };
    // Flexible: a short row is reported with its line below, not as the reader's error.
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(csv.as_bytes());
    let header = reader
        .headers()
        .map_err(|e| bad(1, &format!("unreadable header: {e}")))?;
    if header.is_empty() {
        return Err(bad(1, "empty chart"));
    }
    if header.len() < 8 || header.iter().zip(&CHART_COLUMNS[..8]).any(|(h, c)| h != *c) {
        return Err(bad(1, "unexpected header"));
    }
    let mut out = Vec::new();
    for record in reader.records() {
        let f = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            bad(line, &format!("unreadable record: {e}"))
        })?;
        let line = f.position().map_or(0, |p| p.line() as usize);
        if f.len() < 8 {
            return Err(bad(line, "expected at least 8 fields"));
        }
        // A chart that records its model options (columns 14-16, as `dem-fit reach`
        // writes them) must be of the paper's model: the fit calibrates that one.
        if f.len() >= 16 && (&f[13] != "1" || &f[14] != "eq3" || &f[15] != "0") {
            return Err(bad(
                line,
                &format!(
                    "charted with model options (repulsion_onset {}, tensile_strain {}, angle_stiffness {}): the fit calibrates the paper's model (1, eq3, 0)",
                    &f[13], &f[14], &f[15]
                ),
            ));
        }
        if &f[3] != "true" {
            continue;
        }
        let num = |k: usize| -> Result<f64> {
            f[k].parse::<f64>()
                .map_err(|_| bad(line, &format!("field {} is not a number", k + 1)))
        };
        let (theta, ratio, gamma) = (num(0)?, num(1)?, num(2)?);
        let (et, ec, st, sc) = (num(4)?, num(5)?, num(6)?, num(7)?);
        let p = ChartPoint {
            theta,
            alpha_over_beta: ratio,
            gamma,
            per_beta: [et, ec, st * ec, sc * ec],
        };
        if p.per_beta.iter().all(|v| v.is_finite() && *v > 0.0) {
            out.push(p);
        }
    }
    if out.is_empty() {
        return Err(bad(1, "no rigid point in the chart"));
    }
    Ok(out)
}

/// Interpolation steps per cell side of [`refined`].
pub const REFINE_STEPS: usize = 5;

/// The charted point with the lowest objective, with its closed-form scale: over the
/// charted points and the chart [`refined`] between them.
pub fn best(points: &[ChartPoint], t: &[f64; 4], w: &Weights) -> Option<(ChartPoint, Scaled)> {
    points
        .iter()
        .copied()
        .chain(refined(points))
        .filter_map(|p| scale(&p.per_beta, t, w).map(|s| (p, s)))
        .min_by(|a, b| a.1.cost.total_cmp(&b.1.cost))
}

/// Points between the charted ones: in every cell of the grid (two neighbouring Θ × two
/// neighbouring α/β at one γ, all four charted), a [`REFINE_STEPS`]² lattice of
/// interpolations, linear in Θ and in ln(α/β), of the logarithms of E_t/β, E_c/β, σt/β
/// and σc/β. The charted grid is coarse in α/β (a factor of about 3), and a material
/// between two charted points is then found between them rather than at the nearer one.
pub fn refined(points: &[ChartPoint]) -> Vec<ChartPoint> {
    let sorted = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let mut out = Vec::new();
    for gamma in sorted(points.iter().map(|p| p.gamma).collect()) {
        let at: Vec<&ChartPoint> = points.iter().filter(|p| p.gamma == gamma).collect();
        let thetas = sorted(at.iter().map(|p| p.theta).collect());
        let ratios = sorted(at.iter().map(|p| p.alpha_over_beta).collect());
        let find = |t: f64, r: f64| {
            at.iter()
                .find(|p| p.theta == t && p.alpha_over_beta == r)
                .copied()
        };
        for tw in thetas.windows(2) {
            for rw in ratios.windows(2) {
                let (Some(a), Some(b), Some(c), Some(d)) = (
                    find(tw[0], rw[0]),
                    find(tw[0], rw[1]),
                    find(tw[1], rw[0]),
                    find(tw[1], rw[1]),
                ) else {
                    continue;
                };
                for i in 0..=REFINE_STEPS {
                    for j in 0..=REFINE_STEPS {
                        let u = i as f64 / REFINE_STEPS as f64;
                        let v = j as f64 / REFINE_STEPS as f64;
                        let mix = |x: f64, y: f64, z: f64, q: f64| {
                            (1.0 - u) * ((1.0 - v) * x + v * y) + u * ((1.0 - v) * z + v * q)
                        };
                        let per_beta: [f64; 4] = std::array::from_fn(|k| {
                            mix(
                                a.per_beta[k].ln(),
                                b.per_beta[k].ln(),
                                c.per_beta[k].ln(),
                                d.per_beta[k].ln(),
                            )
                            .exp()
                        });
                        out.push(ChartPoint {
                            theta: tw[0] + u * (tw[1] - tw[0]),
                            alpha_over_beta: (rw[0].ln() + v * (rw[1].ln() - rw[0].ln())).exp(),
                            gamma,
                            per_beta,
                        });
                    }
                }
            }
        }
    }
    out
}

/// The range [min, max] of each of [`ChartPoint::ratios`] over the chart.
pub fn ratio_ranges(points: &[ChartPoint]) -> [[f64; 2]; 4] {
    let mut r = [[f64::INFINITY, 0.0]; 4];
    for p in points {
        for (k, v) in p.ratios().into_iter().enumerate() {
            r[k][0] = r[k][0].min(v);
            r[k][1] = r[k][1].max(v);
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_charts_parse() {
        for (d, p) in [
            (2, Protocol::Relaxed),
            (2, crate::fit::DEFAULT_PROTOCOL),
            (3, crate::fit::DEFAULT_PROTOCOL),
        ] {
            let (text, name) = bundled(d, p).unwrap();
            let pts = parse(text, name).unwrap();
            assert!(pts.len() >= 9);
            let r = ratio_ranges(&pts);
            assert!(r.iter().all(|[a, b]| a > &0.0 && a < b));
        }
        assert!(bundled(2, Protocol::Polydisperse { width: 0.25 }).is_err());
        // A chart written with model options is refused, one of the paper's model read.
        let head = "theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec,sc_over_st,seeds,e_c_rsem,st_rsem,sc_rsem,repulsion_onset,tensile_strain,angle_stiffness";
        let row = "2,4,0.9,true,0.01,0.02,0.001,0.01,10,4,0.01,0.01,0.01";
        assert!(parse(&format!("{head}\n{row},1,eq3,0\n"), "c.csv").is_ok());
        let e = parse(&format!("{head}\n{row},0.97,0.002,0.1\n"), "c.csv").unwrap_err();
        assert!(e.to_string().contains("model options"), "{e}");
        assert!(bundled(3, Protocol::Relaxed).is_err());
    }

    #[test]
    fn refined_chart_interpolates_between_the_charted_points() {
        let p = |theta: f64, r: f64, x: f64| ChartPoint {
            theta,
            alpha_over_beta: r,
            gamma: 0.9,
            per_beta: [x, 2.0 * x, 3.0 * x, 4.0 * x],
        };
        let pts = [
            p(2.0, 1.0, 1.0),
            p(2.0, 100.0, 4.0),
            p(3.0, 1.0, 9.0),
            p(3.0, 100.0, 36.0),
        ];
        let r = refined(&pts);
        assert_eq!(r.len(), (REFINE_STEPS + 1).pow(2));
        // The corners' values are 4^v·9^u with u = Θ − 2 and v = log₁₀₀(α/β), which the
        // ln-bilinear interpolation reproduces everywhere in the cell; the corners are
        // the charted points.
        for x in &r {
            let (u, v) = (x.theta - 2.0, x.alpha_over_beta.ln() / 100f64.ln());
            assert!(
                (0.0..=1.0).contains(&u) && (-1e-12..=1.0 + 1e-12).contains(&v),
                "{x:?}"
            );
            let want = 4f64.powf(v) * 9f64.powf(u);
            for k in 0..4 {
                let got = x.per_beta[k] / (k as f64 + 1.0);
                assert!(
                    (got / want - 1.0).abs() < 1e-12,
                    "{x:?}: {got} against {want}"
                );
            }
        }
        for q in &pts {
            assert!(r.iter().any(|x| (x.theta - q.theta).abs() < 1e-12
                && (x.alpha_over_beta / q.alpha_over_beta - 1.0).abs() < 1e-12));
        }
        // An incomplete cell is not interpolated.
        assert!(refined(&pts[..3]).is_empty());
    }

    #[test]
    fn bad_chart_names_the_line() {
        let e = parse("theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec\n0.9,x,0.9,true,1,1,1,1\n", "c.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.csv") && e.contains("line 2"), "{e}");
    }
}
