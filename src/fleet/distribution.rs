//! The fleet's distributions per part number and class: quantiles of |b| and of the drift,
//! and the units whose drift is an outlier by its robust z-score (median and MAD).

use crate::nav::count::to_usize;

/// Median, 90th percentile and maximum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Distribution {
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

/// |z| above this, with z robust (MAD scaled to σ), marks an outlier.
pub const OUTLIER_Z: f64 = 3.0;

/// MAD → σ for normal data.
const MAD_TO_SIGMA: f64 = 1.4826;

/// Nearest-rank quantiles; NaN values sort last and an empty set reads zero.
pub fn distribution(mut v: Vec<f64>) -> Distribution {
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| {
        v.get(to_usize(((v.len() as f64 - 1.0) * p).round()))
            .copied()
            .unwrap_or(0.0)
    };
    Distribution {
        median: q(0.5),
        p90: q(0.9),
        max: v.last().copied().unwrap_or(0.0),
    }
}

/// The robust z-score of each value against the set's median and MAD; `None` when the MAD is
/// zero (no spread to measure against).
pub fn robust_z(values: &[f64]) -> Option<Vec<f64>> {
    let median = distribution(values.to_vec()).median;
    let mad = distribution(values.iter().map(|d| (d - median).abs()).collect()).median;
    (mad > 0.0).then(|| {
        values
            .iter()
            .map(|v| (v - median) / (MAD_TO_SIGMA * mad))
            .collect()
    })
}

/// Indices of the values whose robust |z| exceeds [`OUTLIER_Z`].
pub fn outliers(values: &[f64]) -> Vec<usize> {
    robust_z(values).map_or_else(Vec::new, |z| {
        z.iter()
            .enumerate()
            .filter(|(_, z)| z.abs() > OUTLIER_Z)
            .map(|(i, _)| i)
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let d = distribution((1..=11).map(f64::from).collect());
        assert_eq!((d.median, d.p90, d.max), (6.0, 10.0, 11.0));
        assert_eq!(distribution(Vec::new()).median, 0.0);
    }

    #[test]
    fn one_fast_drifter_among_many_is_the_outlier() {
        let mut v: Vec<f64> = (0..20).map(|i| 1.0 + 0.01 * f64::from(i % 5)).collect();
        v.push(2.0);
        assert_eq!(outliers(&v), [20]);
        assert!(outliers(&[1.0; 8]).is_empty(), "no spread, no outlier");
    }
}
