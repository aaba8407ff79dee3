//! Server-side downsampling of a trend for plots: at most a given number of points, keeping
//! the first and the last, every suspect flight, and each bucket's lowest and highest value —
//! so that a plot of the thinned series shows every extreme and every flag of the full one.

/// The indices (ascending) of `values` to keep so that at most `max_points` remain besides
/// the suspect ones (`suspect[i]`), which are always kept. `max_points` below 4 counts as 4.
pub fn keep(values: &[f64], suspect: &[bool], max_points: usize) -> Vec<usize> {
    let n = values.len();
    let flagged = suspect.iter().filter(|s| **s).count();
    if n.saturating_sub(flagged) <= max_points {
        return (0..n).collect();
    }
    let budget = max_points.max(4);
    // First and last, then a minimum and a maximum per bucket.
    let buckets = (budget - 2) / 2;
    let mut out = vec![0, n - 1];
    out.extend((0..n).filter(|&i| suspect.get(i).copied().unwrap_or(false)));
    let inner = n - 2;
    for b in 0..buckets {
        let (lo, hi) = (1 + b * inner / buckets, 1 + (b + 1) * inner / buckets);
        if lo >= hi {
            continue;
        }
        let by = |f: fn(f64, f64) -> bool| {
            (lo..hi).fold(
                lo,
                |best, i| if f(values[i], values[best]) { i } else { best },
            )
        };
        out.push(by(|a, b| a < b));
        out.push(by(|a, b| a > b));
    }
    out.sort_unstable();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_series_is_kept_whole() {
        assert_eq!(keep(&[1.0, 2.0, 3.0], &[false; 3], 10), vec![0, 1, 2]);
    }

    #[test]
    fn a_long_series_keeps_its_budget_its_ends_its_extremes_and_every_suspect() {
        let n = 10_000;
        let values: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.01).sin()).collect();
        let mut values = values;
        values[4321] = 50.0; // a spike
        values[777] = -50.0; // a dip
        let mut suspect = vec![false; n];
        for i in [5, 1234, 9998] {
            suspect[i] = true;
        }
        let kept = keep(&values, &suspect, 200);
        assert!(kept.len() <= 200 + 3, "{} points", kept.len());
        assert!(kept.len() >= 150, "the budget is used: {}", kept.len());
        for i in [0, n - 1, 4321, 777, 5, 1234, 9998] {
            assert!(kept.contains(&i), "index {i} dropped");
        }
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        // The thinned series spans the full one's range.
        let (lo, hi) = kept.iter().fold((f64::MAX, f64::MIN), |(a, b), &i| {
            (a.min(values[i]), b.max(values[i]))
        });
        assert_eq!((lo, hi), (-50.0, 50.0));
    }
}
