//! Statistics for comparing groups of runs: mean with a 95 % confidence interval, and
//! the Mann–Whitney U test.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

/// Summary of one group's values.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Half-width of the 95 % confidence interval of the mean (Student t); 0 for n < 2.
    pub ci95: f64,
    /// Median.
    pub median: f64,
    /// Sample standard deviation.
    pub sd: f64,
}

/// Mean, 95 % CI half-width, median and standard deviation of `x`.
pub fn summary(x: &[f64]) -> Summary {
    let n = x.len();
    if n == 0 {
        return Summary { n, mean: f64::NAN, ci95: f64::NAN, median: f64::NAN, sd: f64::NAN };
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 { (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { 0.0 };
    let ci95 = if n > 1 {
        let t = StudentsT::new(0.0, 1.0, (n - 1) as f64).map(|d| d.inverse_cdf(0.975)).unwrap_or(f64::NAN);
        t * sd / (n as f64).sqrt()
    } else {
        0.0
    };
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) };
    Summary { n, mean, ci95, median, sd }
}

/// Result of a two-sided Mann–Whitney U test.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MannWhitney {
    /// U of the first group (pairs in which it is larger, ties counting half).
    pub u: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Whether `p` is exact (no ties, small groups) or from the normal approximation
    /// with tie correction.
    pub exact: bool,
    /// Common-language effect size: P(first > second) + ½ P(tie) = U / (n₁ n₂).
    pub effect: f64,
}

/// Two-sided Mann–Whitney U test of `a` against `b`.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> MannWhitney {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 {
        return MannWhitney { u: f64::NAN, p: f64::NAN, exact: false, effect: f64::NAN };
    }
    let mut u = 0.0;
    for x in a {
        for y in b {
            u += if x > y { 1.0 } else if x == y { 0.5 } else { 0.0 };
        }
    }
    let mut all: Vec<f64> = a.iter().chain(b).copied().collect();
    all.sort_by(f64::total_cmp);
    let ties = all.windows(2).any(|w| w[0] == w[1]);
    let effect = u / (n1 * n2) as f64;
    if !ties && n1 * n2 <= 2500 {
        // Exact null distribution of U: counts of arrangements by U, built up one
        // element at a time (c(i, j, u) = c(i−1, j, u−j) + c(i, j−1, u)).
        let max = n1 * n2;
        let mut table: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); n2 + 1]; n1 + 1];
        for i in 0..=n1 {
            for j in 0..=n2 {
                let mut c = vec![0.0; i * j + 1];
                if i == 0 || j == 0 {
                    c[0] = 1.0;
                } else {
                    for (uu, v) in c.iter_mut().enumerate() {
                        let from_a = if uu >= j { table[i - 1][j].get(uu - j).copied().unwrap_or(0.0) } else { 0.0 };
                        let from_b = table[i][j - 1].get(uu).copied().unwrap_or(0.0);
                        *v = from_a + from_b;
                    }
                }
                table[i][j] = c;
            }
        }
        let dist = &table[n1][n2];
        let total: f64 = dist.iter().sum();
        let uu = u.round() as usize;
        let lower: f64 = dist[..=uu.min(max)].iter().sum::<f64>() / total;
        let upper: f64 = dist[uu.min(max)..].iter().sum::<f64>() / total;
        let p = (2.0 * lower.min(upper)).min(1.0);
        return MannWhitney { u, p, exact: true, effect };
    }
    // Normal approximation with tie correction and continuity correction.
    let n = (n1 + n2) as f64;
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1] == all[i] {
            j += 1;
        }
        let t = (j - i + 1) as f64;
        tie_term += t * t * t - t;
        i = j + 1;
    }
    let mu = (n1 * n2) as f64 / 2.0;
    let var = (n1 * n2) as f64 / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)));
    if var <= 0.0 {
        return MannWhitney { u, p: 1.0, exact: false, effect };
    }
    let z = ((u - mu).abs() - 0.5).max(0.0) / var.sqrt();
    let p = Normal::new(0.0, 1.0).map(|d| 2.0 * (1.0 - d.cdf(z))).unwrap_or(f64::NAN).min(1.0);
    MannWhitney { u, p, exact: false, effect }
}

/// Ranks of `x` from 1, ties sharing their mean rank.
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of paired values: Pearson's correlation of their ranks.
/// NaN when either side is constant or there are fewer than two pairs.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() || a.len() < 2 {
        return f64::NAN;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa == 0.0 || sbb == 0.0 {
        return f64::NAN;
    }
    sab / (saa * sbb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_ci_median() {
        let s = summary(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(s.mean, 3.0);
        assert_eq!(s.median, 3.0);
        // t(0.975, 4) = 2.776; sd = 1.5811
        assert!((s.ci95 - 2.776 * 1.5811 / 5f64.sqrt()).abs() < 1e-3, "{}", s.ci95);
    }

    #[test]
    fn exact_mann_whitney_matches_tables() {
        // Fully separated groups of 5: the smallest possible two-sided p = 2 / C(10,5).
        let r = mann_whitney(&[6.0, 7.0, 8.0, 9.0, 10.0], &[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!(r.exact);
        assert_eq!(r.u, 25.0);
        assert!((r.p - 2.0 / 252.0).abs() < 1e-12, "{}", r.p);
        // Interleaved: no evidence.
        let r = mann_whitney(&[1.0, 3.0, 5.0, 7.0], &[2.0, 4.0, 6.0, 8.0]);
        assert!(r.p > 0.5, "{}", r.p);
        // n = 3, 3, U = 0: p = 2/20.
        let r = mann_whitney(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]);
        assert!((r.p - 0.1).abs() < 1e-12);
    }

    #[test]
    fn ties_use_the_corrected_normal_approximation() {
        let r = mann_whitney(&[1.0, 1.0, 2.0, 2.0, 3.0, 9.0, 9.0, 9.0], &[0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 0.0, 0.0]);
        assert!(!r.exact);
        assert!(r.p > 0.0 && r.p < 0.05, "{}", r.p);
        assert!(r.effect > 0.8);
    }

    #[test]
    fn spearman_matches_the_textbook_example() {
        // IQ against hours of television, the standard worked example: rho = -29/165.
        let iq = [106.0, 86.0, 100.0, 101.0, 99.0, 103.0, 97.0, 113.0, 112.0, 110.0];
        let tv = [7.0, 0.0, 27.0, 50.0, 28.0, 29.0, 20.0, 12.0, 6.0, 17.0];
        assert!((spearman(&iq, &tv) + 29.0 / 165.0).abs() < 1e-12);
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]), 1.0);
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), -1.0);
        assert!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_nan());
        assert_eq!(ranks(&[2.0, 1.0, 2.0, 5.0]), vec![2.5, 1.0, 2.5, 4.0]);
    }
}
