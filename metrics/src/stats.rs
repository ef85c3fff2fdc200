//! Metric definitions and confidence intervals: mask IoU, mean, the seeded (cluster)
//! percentile bootstrap and the Wilson score interval.
//!
//! Which interval the tables use: Table I reports a 95% percentile bootstrap over query
//! clusters (all eval-view records of one (scene, method, query) resampled together, since
//! views of one query are not independent); Table II reports a 95% percentile bootstrap over
//! trials, and also carries the Wilson score interval (`success_ci_wilson`) as the
//! closed-form alternative, which behaves better near 0% and 100%. Bootstrap defaults:
//! B = 2000 resamples, 95%, seed 0, ChaCha8 stream: same records, same interval, bit for bit.

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::MetricsError;

/// A closed confidence interval `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

impl Interval {
    /// Whether `x` lies inside the interval (bounds included).
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

/// IoU of two boolean masks of the same length: |a and b| / |a or b|. Two empty masks agree
/// perfectly (IoU 1).
pub fn mask_iou(a: &[bool], b: &[bool]) -> Result<f64, MetricsError> {
    if a.len() != b.len() {
        return Err(MetricsError::LengthMismatch {
            what: "mask IoU",
            left: a.len(),
            right: b.len(),
        });
    }
    let (mut inter, mut union) = (0u64, 0u64);
    for (&x, &y) in a.iter().zip(b) {
        inter += u64::from(x && y);
        union += u64::from(x || y);
    }
    Ok(if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    })
}

/// Arithmetic mean; `None` for no values.
pub fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// Settings of the percentile bootstrap (missing fields take the defaults when parsed).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BootstrapConfig {
    /// Resamples B (default: 2000).
    pub resamples: u32,
    /// Confidence level in (0, 1) (default: 0.95).
    pub confidence: f64,
    /// Seed of the resampling stream (default: 0); each method's stream is derived from it
    /// and the method id.
    pub seed: u64,
}

impl Default for BootstrapConfig {
    fn default() -> Self {
        Self {
            resamples: 2000,
            confidence: 0.95,
            seed: 0,
        }
    }
}

impl BootstrapConfig {
    pub(crate) fn check(&self) -> Result<(), MetricsError> {
        if self.resamples == 0 {
            return Err(MetricsError::InvalidParameter {
                name: "bootstrap resamples",
                problem: "must be at least 1".into(),
            });
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(MetricsError::InvalidParameter {
                name: "bootstrap confidence",
                problem: format!("{} is not in (0, 1)", self.confidence),
            });
        }
        Ok(())
    }
}

/// One cluster of the cluster bootstrap: the sum of its values and how many there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cluster {
    /// Sum of the cluster's values.
    pub sum: f64,
    /// Number of values in the cluster (> 0).
    pub count: f64,
}

/// The clusters of labelled values: one per distinct label (in label order), its values
/// summed and counted (the input of [`cluster_bootstrap_ci`] for records grouped by, e.g.,
/// scene and query).
pub fn clusters_by_label<'a>(samples: impl IntoIterator<Item = (&'a str, f64)>) -> Vec<Cluster> {
    let mut clusters: std::collections::BTreeMap<&str, Cluster> = Default::default();
    for (label, v) in samples {
        let c = clusters.entry(label).or_insert(Cluster {
            sum: 0.0,
            count: 0.0,
        });
        c.sum += v;
        c.count += 1.0;
    }
    clusters.into_values().collect()
}

/// FNV-1a 64 of a string: a stable (platform- and version-independent) stream label.
pub fn stable_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Linear-interpolation quantile (type 7) of sorted values, `q` in \[0, 1\].
pub(crate) fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (pos - i as f64) * (sorted[j] - sorted[i])
}

/// Percentile bootstrap CI of the pooled mean (sum of sums / sum of counts) resampling whole
/// clusters with replacement. `stream` labels the resampling stream (e.g. the method id).
pub fn cluster_bootstrap_ci(
    clusters: &[Cluster],
    cfg: &BootstrapConfig,
    stream: &str,
) -> Result<Interval, MetricsError> {
    cfg.check()?;
    if clusters.is_empty() {
        return Err(MetricsError::Empty("bootstrap clusters"));
    }
    if clusters
        .iter()
        .any(|c| !c.sum.is_finite() || !c.count.is_finite() || c.count <= 0.0)
    {
        return Err(MetricsError::NotFinite("bootstrap cluster"));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ stable_hash(stream));
    let n = clusters.len();
    let mut stats: Vec<f64> = (0..cfg.resamples)
        .map(|_| {
            let (mut s, mut c) = (0.0, 0.0);
            for _ in 0..n {
                let k = &clusters[rng.random_range(0..n)];
                s += k.sum;
                c += k.count;
            }
            s / c
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let alpha = 1.0 - cfg.confidence;
    Ok(Interval {
        lo: quantile_sorted(&stats, alpha / 2.0),
        hi: quantile_sorted(&stats, 1.0 - alpha / 2.0),
    })
}

/// Percentile bootstrap CI of the mean of independent values (each value its own cluster).
pub fn bootstrap_mean_ci(
    values: &[f64],
    cfg: &BootstrapConfig,
    stream: &str,
) -> Result<Interval, MetricsError> {
    let clusters: Vec<Cluster> = values
        .iter()
        .map(|&v| Cluster { sum: v, count: 1.0 })
        .collect();
    cluster_bootstrap_ci(&clusters, cfg, stream)
}

/// Two-sided standard normal quantile for a confidence level (Acklam's rational
/// approximation of the inverse normal CDF, relative error < 1.2e-9).
pub fn normal_quantile_two_sided(confidence: f64) -> Result<f64, MetricsError> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(MetricsError::InvalidParameter {
            name: "confidence",
            problem: format!("{confidence} is not in (0, 1)"),
        });
    }
    Ok(inverse_normal_cdf(0.5 + confidence / 2.0))
}

fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const P_LOW: f64 = 0.02425;
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Wilson score interval of a success rate `successes / trials` at a confidence level.
pub fn wilson_interval(
    successes: u32,
    trials: u32,
    confidence: f64,
) -> Result<Interval, MetricsError> {
    if trials == 0 {
        return Err(MetricsError::Empty("Wilson interval trials"));
    }
    if successes > trials {
        return Err(MetricsError::InvalidParameter {
            name: "Wilson successes",
            problem: format!("{successes} successes in {trials} trials"),
        });
    }
    let z = normal_quantile_two_sided(confidence)?;
    let n = f64::from(trials);
    let p = f64::from(successes) / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Ok(Interval {
        lo: (centre - half).max(0.0),
        hi: (centre + half).min(1.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_counts_intersection_over_union() {
        let a = [true, true, false, false, true];
        let b = [true, false, true, false, true];
        assert_eq!(mask_iou(&a, &b).unwrap(), 2.0 / 4.0);
        assert_eq!(mask_iou(&a, &a).unwrap(), 1.0);
        assert_eq!(mask_iou(&[false; 3], &[false; 3]).unwrap(), 1.0);
        assert_eq!(mask_iou(&[true, false], &[false, true]).unwrap(), 0.0);
        assert!(matches!(
            mask_iou(&a, &b[..4]),
            Err(MetricsError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn mean_of_values() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(mean(&[]), None);
    }

    #[test]
    fn bootstrap_of_constant_data_is_degenerate() {
        let ci = bootstrap_mean_ci(&[0.7; 20], &BootstrapConfig::default(), "m").unwrap();
        assert!((ci.lo - 0.7).abs() < 1e-12 && (ci.hi - 0.7).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_matches_normal_approximation_on_binary_data() {
        // 400 values, half ones: the mean's standard error is sqrt(0.25 / 400) = 0.025, so
        // the 95% interval is about 0.5 +- 0.049.
        let values: Vec<f64> = (0..400).map(|i| f64::from(i % 2)).collect();
        let ci = bootstrap_mean_ci(&values, &BootstrapConfig::default(), "m").unwrap();
        assert!((ci.lo - 0.451).abs() < 0.01, "{ci:?}");
        assert!((ci.hi - 0.549).abs() < 0.01, "{ci:?}");
        let again = bootstrap_mean_ci(&values, &BootstrapConfig::default(), "m").unwrap();
        assert_eq!(ci, again, "same seed, same interval");
        let other = bootstrap_mean_ci(&values, &BootstrapConfig::default(), "other").unwrap();
        assert_ne!(ci, other, "streams are labelled");
    }

    #[test]
    fn cluster_bootstrap_is_wider_than_treating_correlated_views_as_independent() {
        // 20 queries, 6 identical views each: the effective sample size is 20, not 120.
        let per_query: Vec<f64> = (0..20).map(|i| f64::from(i % 2)).collect();
        let clusters: Vec<Cluster> = per_query
            .iter()
            .map(|&v| Cluster {
                sum: 6.0 * v,
                count: 6.0,
            })
            .collect();
        let flat: Vec<f64> = per_query
            .iter()
            .flat_map(|&v| std::iter::repeat_n(v, 6))
            .collect();
        let cfg = BootstrapConfig::default();
        let c = cluster_bootstrap_ci(&clusters, &cfg, "m").unwrap();
        let f = bootstrap_mean_ci(&flat, &cfg, "m").unwrap();
        assert!(c.hi - c.lo > 1.8 * (f.hi - f.lo), "{c:?} vs {f:?}");
        // sqrt(0.25 / 20) * 1.96 = 0.219.
        assert!(((c.hi - c.lo) / 2.0 - 0.219).abs() < 0.03, "{c:?}");
    }

    #[test]
    fn bootstrap_refuses_bad_input() {
        let cfg = BootstrapConfig::default();
        assert!(matches!(
            bootstrap_mean_ci(&[], &cfg, "m"),
            Err(MetricsError::Empty(_))
        ));
        assert!(bootstrap_mean_ci(&[f64::NAN], &cfg, "m").is_err());
        let bad = BootstrapConfig {
            confidence: 1.0,
            ..cfg
        };
        assert!(bootstrap_mean_ci(&[1.0], &bad, "m").is_err());
    }

    #[test]
    fn wilson_matches_a_known_value() {
        // 8 of 10 at 95%: [0.4902, 0.9433] (Wilson 1927; e.g. Newcombe 1998, method 3).
        let ci = wilson_interval(8, 10, 0.95).unwrap();
        assert!((ci.lo - 0.4902).abs() < 1e-4, "{ci:?}");
        assert!((ci.hi - 0.9433).abs() < 1e-4, "{ci:?}");
        let all = wilson_interval(10, 10, 0.95).unwrap();
        assert_eq!(all.hi, 1.0);
        assert!(all.lo > 0.69 && all.lo < 0.73, "{all:?}");
        assert!(wilson_interval(0, 0, 0.95).is_err());
        assert!(wilson_interval(3, 2, 0.95).is_err());
    }

    #[test]
    fn normal_quantile_matches_tables() {
        assert!((normal_quantile_two_sided(0.95).unwrap() - 1.959_964).abs() < 1e-6);
        assert!((normal_quantile_two_sided(0.99).unwrap() - 2.575_829).abs() < 1e-6);
    }
}
