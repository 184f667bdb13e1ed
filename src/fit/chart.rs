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

/// The bundled 2D chart of a protocol and its name; an error for a protocol without one.
pub fn bundled_2d(protocol: Protocol) -> Result<(&'static str, &'static str)> {
    match protocol {
        Protocol::Relaxed => Ok((CHART_2D, "fits/reach-2d.csv (bundled)")),
        Protocol::Bidisperse { radius_ratio } if radius_ratio == DEFAULT_RADIUS_RATIO => Ok((
            CHART_2D_BIDISPERSE,
            "fits/reach-2d-bidisperse.csv (bundled)",
        )),
        p => Err(DemError::invalid(
            "packing",
            format!("{p:?}"),
            format!(
                "a protocol with a bundled 2D chart: relaxed, or bidisperse with radius ratio {DEFAULT_RADIUS_RATIO}"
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

/// Parses a chart in the format of `dem-fit reach` (header
/// `theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec,...`);
/// points that were not rigid are dropped.
pub fn parse(csv: &str, name: &str) -> Result<Vec<ChartPoint>> {
    let bad = |line: usize, msg: &str| DemError::Parse {
        path: name.to_string(),
        message: format!("line {line}: {msg}"),
    };
    let mut lines = csv.lines().enumerate();
    let (_, header) = lines.next().ok_or_else(|| bad(1, "empty chart"))?;
    if !header.starts_with(
        "theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec",
    ) {
        return Err(bad(1, "unexpected header"));
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 8 {
            return Err(bad(i + 1, "expected at least 8 fields"));
        }
        if f[3] != "true" {
            continue;
        }
        let num = |k: usize| -> Result<f64> {
            f[k].parse::<f64>()
                .map_err(|_| bad(i + 1, &format!("field {} is not a number", k + 1)))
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

/// The charted point with the lowest objective, with its closed-form scale.
pub fn best(points: &[ChartPoint], t: &[f64; 4], w: &Weights) -> Option<(ChartPoint, Scaled)> {
    points
        .iter()
        .filter_map(|p| scale(&p.per_beta, t, w).map(|s| (*p, s)))
        .min_by(|a, b| a.1.cost.total_cmp(&b.1.cost))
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
        for p in [Protocol::Relaxed, crate::fit::DEFAULT_PROTOCOL] {
            let (text, name) = bundled_2d(p).unwrap();
            let pts = parse(text, name).unwrap();
            assert!(pts.len() >= 10);
            let r = ratio_ranges(&pts);
            assert!(r.iter().all(|[a, b]| a > &0.0 && a < b));
        }
        assert!(bundled_2d(Protocol::Polydisperse { width: 0.25 }).is_err());
    }

    #[test]
    fn bad_chart_names_the_line() {
        let e = parse("theta,alpha_over_beta,gamma,rigid,e_t_over_beta,e_c_over_beta,st_over_ec,sc_over_ec\n0.9,x,0.9,true,1,1,1,1\n", "c.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.csv") && e.contains("line 2"), "{e}");
    }
}
