//! The statistics of evaluations and reports, in one place: the Wilson interval of a success
//! rate, the median, the mean and Student-t interval over seeds, and curves of several runs aligned by
//! iteration.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// The 95% Wilson score interval of k successes in n trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let n_f = n as f64;
    let p = k as f64 / n_f;
    let denom = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denom;
    let half = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The median, the mean of the two middle values for an even count (NaN for none; sorts `v`).
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    quantile_of_sorted(v, 0.5)
}

/// The p-th percentile (p in 0..=100) with linear interpolation between the closest ranks,
/// numpy's default: p = 50 is the median (NaN for an empty sample).
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    quantile_of_sorted(&v, p / 100.0)
}

/// The q-quantile (q in 0..=1) of a sorted sample, interpolated between the closest ranks.
fn quantile_of_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    if lo == hi {
        v[lo]
    } else {
        v[lo] + (h - lo as f64) * (v[hi] - v[lo])
    }
}

/// The 97.5% quantile of Student's t with `df` degrees of freedom (NaN for df = 0).
pub fn t975(df: usize) -> f64 {
    if df == 0 {
        return f64::NAN;
    }
    StudentsT::new(0.0, 1.0, df as f64)
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(f64::NAN)
}

/// Mean and half-width of the 95% t-interval (0 for a single sample).
pub fn mean_ci(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t975(n - 1) * (var / n as f64).sqrt())
}

/// One point of curves aligned by iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct Aligned {
    pub iter: i64,
    /// The least and the largest minutes of data the curves have at this iteration (they
    /// differ when episodes were cut short).
    pub minutes: (f64, f64),
    /// Each curve's value, in the curves' order.
    pub values: Vec<f64>,
}

/// Curves of (iteration, minutes of data, value) aligned by iteration: the iterations every
/// curve has, in the first curve's order; nothing is interpolated or invented.
pub fn align(curves: &[&[(i64, f64, f64)]]) -> Vec<Aligned> {
    let Some(first) = curves.first() else {
        return Vec::new();
    };
    first
        .iter()
        .filter_map(|&(k, _, _)| {
            let at: Vec<(f64, f64)> = curves
                .iter()
                .map(|c| c.iter().find(|p| p.0 == k).map(|p| (p.1, p.2)))
                .collect::<Option<_>>()?;
            let lo = at.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
            let hi = at.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            Some(Aligned {
                iter: k,
                minutes: (lo, hi),
                values: at.iter().map(|p| p.1).collect(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_known_values() {
        // 95 of 100: Wilson interval (0.888, 0.978) to 3 decimals.
        let [lo, hi] = wilson95(95, 100);
        assert!(
            (lo - 0.8882).abs() < 5e-4 && (hi - 0.9785).abs() < 5e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 5e-4, "{hi}");
    }

    #[test]
    fn median_is_the_middle_or_the_mean_of_the_two_middles() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median(&mut [7.0]), 7.0);
        assert_eq!(median(&mut [0.6, 0.2]), 0.4);
    }

    #[test]
    fn percentile_interpolates_between_ranks_as_numpy() {
        // numpy.percentile([1, 2, 3, 4, 10], [0, 50, 90, 100]) = [1, 3, 7.6, 10].
        let xs = [10.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&xs, 0.0), 1.0);
        assert_eq!(percentile(&xs, 50.0), 3.0);
        assert!((percentile(&xs, 90.0) - 7.6).abs() < 1e-12);
        assert_eq!(percentile(&xs, 100.0), 10.0);
        assert_eq!(percentile(&[4.0, 1.0], 50.0), 2.5);
        assert!(percentile(&[], 50.0).is_nan());
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn t_quantiles_match_the_tables() {
        // Student's t, 97.5%: df 1, 2, 4, 30, 120 (printed tables, 3 decimals).
        for (df, t) in [
            (1, 12.706),
            (2, 4.303),
            (4, 2.776),
            (30, 2.042),
            (120, 1.980),
        ] {
            assert!((t975(df) - t).abs() < 5e-4, "df {df}: {}", t975(df));
        }
        assert!(t975(0).is_nan());
        // 0.5, 0.7, 0.9: mean 0.7, sd 0.2, half-width 4.303·0.2/√3 = 0.4969.
        let (m, h) = mean_ci(&[0.5, 0.7, 0.9]);
        assert!((m - 0.7).abs() < 1e-12);
        assert!((h - 0.49687).abs() < 1e-4, "{h}");
        assert_eq!(mean_ci(&[0.3]).1, 0.0);
    }

    #[test]
    fn curves_align_on_the_iterations_all_have() {
        let a = [(0, 0.1, 0.5), (5, 1.0, 0.6), (10, 2.0, 0.7)];
        let b = [(0, 0.1, 0.4), (10, 1.9, 0.9)];
        let al = align(&[&a, &b]);
        assert_eq!(al.len(), 2);
        assert_eq!(al[1].iter, 10);
        assert_eq!(al[1].minutes, (1.9, 2.0));
        assert_eq!(al[1].values, vec![0.7, 0.9]);
        assert!(align(&[]).is_empty());
    }
}
