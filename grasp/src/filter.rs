//! The normal-guided force-closure filter (GaussianGrasper Sec. III-C-3).
//!
//! For each proposal: the two contact points where the closing line meets the object surface
//! (the outermost object-cloud points within `line_radius_m` of the line on each side, where
//! the closing pads touch first; the radius doubles up to twice when no point is that close),
//! the surface normal at each contact (the sign-aligned mean of the source normals of the
//! object points within `normal_radius_m` of the contact), and the unsigned angle between the
//! grasping line and each normal, `acos(|n . y|)`. A proposal is feasible when the two angles
//! sum to at most `theta_thre_rad`. The best-scoring feasible proposal is chosen; when none is
//! feasible, [`Fallback`] decides.
//!
//! Normals come from a [`NormalSource`]: the caller fills the object cloud's normals from the
//! field's rendered normals (back-projected with the mask) or from the shortest axes of the
//! Gaussians whose centres form the cloud; the filter reads only the normals it is given.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::Grasp;
use crate::cloud::{PointCloud, PointIndex};

/// Per-point surface normals for the object cloud (sign arbitrary).
pub trait NormalSource {
    /// The unit normal of object point `index`, `None` when unknown.
    fn normal(&self, index: usize) -> Option<Vec3>;
}

impl NormalSource for PointCloud {
    fn normal(&self, index: usize) -> Option<Vec3> {
        self.normals.as_ref()?.get(index).copied()
    }
}

impl NormalSource for [Vec3] {
    fn normal(&self, index: usize) -> Option<Vec3> {
        self.get(index).copied()
    }
}

/// What to execute when no proposal passes the filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Fallback {
    /// The proposal with the smallest angle sum (the one closest to passing); proposals
    /// without contacts come last.
    SmallestAngleSum,
    /// The best-scoring proposal, as without the filter (the default: the robot still
    /// attempts a grasp, as the paper's pipeline always executes one, and falls back on the
    /// detector's own ranking rather than on normals the filter just found wanting).
    BestScore,
    /// No grasp.
    NoGrasp,
}

/// Configuration of the normal filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FilterConfig {
    /// Largest feasible sum of the two contact angles (rad; default 90 degrees, picked by
    /// `harness`'s `theta_sweep` example on training seeds 1000-1009 of the quick preset: the
    /// threshold whose executed grasps, on `ours`' own rendered normals and the simulated UR5,
    /// most often succeeded (57.4 % of 639 trials; score order 54.8 %, paired difference +2.7
    /// points, 95 % CI [0.3, 5.3]; tighter thresholds fall back on the score order more often:
    /// 25 degrees in 49.8 % of the trials, 5 degrees in 98.2 %)).
    pub theta_thre_rad: f32,
    /// Distance from the closing line within which object points count as on the line
    /// (m; default 0.003).
    pub line_radius_m: f32,
    /// Neighbourhood of a contact whose normals are averaged (m; default 0.005).
    pub normal_radius_m: f32,
    /// What to choose when nothing is feasible (default [`Fallback::BestScore`]).
    pub fallback: Fallback,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            theta_thre_rad: 90f32.to_radians(),
            line_radius_m: 0.003,
            normal_radius_m: 0.005,
            fallback: Fallback::BestScore,
        }
    }
}

/// One estimated contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactEstimate {
    /// Contact point, an object-cloud point (world frame, m).
    pub point: Vec3,
    /// Unit normal there, oriented away from the grasp centre along the closing line.
    pub normal: Vec3,
    /// Unsigned angle between the closing line and the normal (rad), in [0, pi/2].
    pub angle_rad: f32,
}

/// The filter's verdict on one proposal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterVerdict {
    /// Contacts on the -y and +y sides, `None` when the closing line misses the cloud or the
    /// source has no normal near a contact.
    pub contacts: Option<[ContactEstimate; 2]>,
    /// Sum of the two angles (rad), `None` without contacts.
    pub angle_sum_rad: Option<f32>,
    /// Whether the angle sum is at most `theta_thre_rad`.
    pub feasible: bool,
}

/// Which proposal to execute.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Selection {
    /// The best-scoring feasible proposal (index into the proposals).
    Feasible {
        /// Proposal index.
        index: usize,
    },
    /// No proposal was feasible; the fallback rule chose this one.
    Fallback {
        /// Proposal index.
        index: usize,
        /// The rule that chose it.
        rule: Fallback,
    },
    /// Nothing to execute.
    NoGrasp {
        /// Why.
        reason: String,
    },
}

impl Selection {
    /// The chosen proposal index, if any.
    pub fn index(&self) -> Option<usize> {
        match self {
            Selection::Feasible { index } | Selection::Fallback { index, .. } => Some(*index),
            Selection::NoGrasp { .. } => None,
        }
    }
}

/// Verdicts for every proposal and the selection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterOutcome {
    /// One verdict per proposal, in proposal order.
    pub verdicts: Vec<FilterVerdict>,
    /// The chosen proposal.
    pub selection: Selection,
}

impl FilterOutcome {
    /// Whether any proposal passed.
    pub fn any_feasible(&self) -> bool {
        self.verdicts.iter().any(|v| v.feasible)
    }

    /// The order in which a robot tries `proposals` (the ones this outcome judged): the
    /// feasible ones by descending score, then the others as `fallback` ranks them
    /// ([`Fallback::BestScore`]: by descending score; [`Fallback::SmallestAngleSum`]: by
    /// ascending angle sum, those without contacts last; [`Fallback::NoGrasp`]: none). The
    /// first entry is [`Self::selection`]'s. Ties go to the lower index.
    pub fn execution_order(&self, proposals: &[Grasp], fallback: Fallback) -> Vec<usize> {
        let by_score = |a: &usize, b: &usize| {
            proposals[*b]
                .score
                .total_cmp(&proposals[*a].score)
                .then(a.cmp(b))
        };
        let n = proposals.len().min(self.verdicts.len());
        let (mut passed, mut rest): (Vec<usize>, Vec<usize>) =
            (0..n).partition(|&i| self.verdicts[i].feasible);
        passed.sort_by(by_score);
        match fallback {
            Fallback::NoGrasp => rest.clear(),
            Fallback::BestScore => rest.sort_by(by_score),
            Fallback::SmallestAngleSum => rest.sort_by(|a, b| {
                let key = |i: usize| self.verdicts[i].angle_sum_rad.unwrap_or(f32::INFINITY);
                key(*a).total_cmp(&key(*b)).then_with(|| by_score(a, b))
            }),
        }
        passed.extend(rest);
        passed
    }
}

/// Bad filter input.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum FilterError {
    /// A configuration value is out of range.
    #[error("filter config: {0}")]
    InvalidConfig(String),
    /// An object point is NaN or infinite.
    #[error("object cloud point {0} is not finite")]
    NonFinitePoint(usize),
}

impl FilterConfig {
    /// Checks ranges; `Err` names the field.
    pub fn validate(&self) -> Result<(), FilterError> {
        for (name, v) in [
            ("theta_thre_rad", self.theta_thre_rad),
            ("line_radius_m", self.line_radius_m),
            ("normal_radius_m", self.normal_radius_m),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(FilterError::InvalidConfig(format!(
                    "{name} must be >= 0 and finite (is {v})"
                )));
            }
        }
        Ok(())
    }
}

/// Estimates the two contacts of `grasp` on the object cloud (see the module docs).
pub fn estimate_contacts(
    grasp: &Grasp,
    points: &[Vec3],
    index: &PointIndex,
    normals: &(impl NormalSource + ?Sized),
    config: &FilterConfig,
) -> Option<[ContactEstimate; 2]> {
    if !grasp.to_row().iter().all(|v| v.is_finite()) {
        return None;
    }
    let y = grasp.closing();
    let reach = 0.5 * grasp.width_m + 0.01;
    let near: Vec<(usize, Vec3)> = index
        .within(grasp.translation, reach + 4.0 * config.line_radius_m)
        .into_iter()
        .map(|i| (i, grasp.to_grasp_frame(points[i])))
        .collect();
    let mut radius = config.line_radius_m;
    for _ in 0..3 {
        let on_line = near
            .iter()
            .filter(|(_, q)| q.y.abs() <= reach && (q.x * q.x + q.z * q.z) <= radius * radius);
        let mut lo: Option<(usize, f32)> = None;
        let mut hi: Option<(usize, f32)> = None;
        for (i, q) in on_line {
            if lo.is_none_or(|(_, v)| q.y < v) {
                lo = Some((*i, q.y));
            }
            if hi.is_none_or(|(_, v)| q.y > v) {
                hi = Some((*i, q.y));
            }
        }
        if let (Some((li, ly)), Some((hi_i, hy))) = (lo, hi)
            && hy - ly > 1e-3
        {
            let contact = |i: usize, outward: Vec3| -> Option<ContactEstimate> {
                let p = points[i];
                let mut sum = Vec3::ZERO;
                for j in index.within(p, config.normal_radius_m) {
                    if let Some(n) = normals.normal(j).filter(|n| n.is_finite()) {
                        sum += if n.dot(outward) < 0.0 { -n } else { n };
                    }
                }
                let n = sum.try_normalize()?;
                Some(ContactEstimate {
                    point: p,
                    normal: n,
                    angle_rad: n.dot(y).abs().clamp(0.0, 1.0).acos(),
                })
            };
            return Some([contact(li, -y)?, contact(hi_i, y)?]);
        }
        radius *= 2.0;
    }
    None
}

/// Runs the filter over `proposals` (sorted best first or not: the best score wins) with the
/// object cloud `points` and its `normals`. Proposals are checked in parallel (rayon); the
/// verdicts keep the proposal order, so the outcome does not depend on the thread count.
pub fn normal_filter(
    proposals: &[Grasp],
    points: &[Vec3],
    normals: &(impl NormalSource + Sync + ?Sized),
    config: &FilterConfig,
) -> Result<FilterOutcome, FilterError> {
    config.validate()?;
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(FilterError::NonFinitePoint(i));
    }
    let index = PointIndex::new(points);
    let verdicts: Vec<FilterVerdict> = proposals
        .par_iter()
        .map(|g| {
            let contacts = estimate_contacts(g, points, &index, normals, config);
            let angle_sum_rad = contacts.map(|[a, b]| a.angle_rad + b.angle_rad);
            FilterVerdict {
                contacts,
                angle_sum_rad,
                feasible: angle_sum_rad.is_some_and(|s| s <= config.theta_thre_rad),
            }
        })
        .collect();
    let best_by = |keep: &dyn Fn(usize) -> bool| {
        (0..proposals.len()).filter(|i| keep(*i)).max_by(|a, b| {
            proposals[*a]
                .score
                .total_cmp(&proposals[*b].score)
                .then(b.cmp(a))
        })
    };
    let selection = if proposals.is_empty() {
        Selection::NoGrasp {
            reason: "no proposals".into(),
        }
    } else if let Some(index) = best_by(&|i| verdicts[i].feasible) {
        Selection::Feasible { index }
    } else {
        match config.fallback {
            Fallback::NoGrasp => Selection::NoGrasp {
                reason: format!(
                    "none of {} proposals has a contact angle sum <= {:.1} degrees",
                    proposals.len(),
                    config.theta_thre_rad.to_degrees()
                ),
            },
            Fallback::BestScore => Selection::Fallback {
                index: best_by(&|_| true).unwrap_or(0),
                rule: Fallback::BestScore,
            },
            Fallback::SmallestAngleSum => {
                let index = (0..proposals.len())
                    .min_by(|a, b| {
                        let key = |i: usize| verdicts[i].angle_sum_rad.unwrap_or(f32::INFINITY);
                        key(*a)
                            .total_cmp(&key(*b))
                            .then(proposals[*b].score.total_cmp(&proposals[*a].score))
                            .then(a.cmp(b))
                    })
                    .unwrap_or(0);
                Selection::Fallback {
                    index,
                    rule: Fallback::SmallestAngleSum,
                }
            }
        }
    };
    Ok(FilterOutcome {
        verdicts,
        selection,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat3;

    /// Two parallel walls at y = +-0.02 (normals +-y), 1 mm grid, x, z in [-0.01, 0.01].
    fn walls() -> (Vec<Vec3>, Vec<Vec3>) {
        let mut points = Vec::new();
        let mut normals = Vec::new();
        for side in [-1.0f32, 1.0] {
            for i in -10..=10 {
                for k in -10..=10 {
                    points.push(Vec3::new(i as f32 * 0.001, side * 0.02, k as f32 * 0.001));
                    normals.push(Vec3::Y * side);
                }
            }
        }
        (points, normals)
    }

    fn grasp(closing: Vec3, centre: Vec3, score: f32) -> Grasp {
        let x = Vec3::Z.cross(closing).normalize();
        let y = closing.normalize();
        Grasp {
            score,
            width_m: 0.05,
            height_m: 0.022,
            depth_m: 0.02,
            rotation: Mat3::from_cols(x, y, x.cross(y)),
            translation: centre,
            object_id: 0,
        }
    }

    #[test]
    fn angles_follow_the_closing_line() {
        let (points, normals) = walls();
        let t = 10f32.to_radians();
        let square = grasp(Vec3::Y, Vec3::ZERO, 0.5);
        let tilted = grasp(Vec3::new(t.sin(), t.cos(), 0.0), Vec3::ZERO, 0.9);
        let cfg = FilterConfig::default();
        let out = normal_filter(&[square, tilted], &points, normals.as_slice(), &cfg).unwrap();
        let s = out.verdicts[0].angle_sum_rad.unwrap();
        let u = out.verdicts[1].angle_sum_rad.unwrap();
        assert!(s < 1e-4, "{s}");
        assert!((u - 2.0 * t).abs() < 0.02, "{} vs {}", u.to_degrees(), 20.0);
        let [a, b] = out.verdicts[0].contacts.unwrap();
        assert!((a.point.y + 0.02).abs() < 1e-6 && (b.point.y - 0.02).abs() < 1e-6);
        assert!(
            a.normal.dot(-Vec3::Y) > 0.99,
            "oriented away from the centre"
        );
        // Both pass the default 90 degrees; at 15 only the square, lower-scored one does.
        let strict = FilterConfig {
            theta_thre_rad: 15f32.to_radians(),
            ..cfg.clone()
        };
        let out = normal_filter(&[square, tilted], &points, normals.as_slice(), &strict).unwrap();
        assert_eq!(out.selection, Selection::Feasible { index: 0 });
    }

    #[test]
    fn fallbacks_when_nothing_is_feasible() {
        let (points, normals) = walls();
        let t = 40f32.to_radians();
        let g1 = grasp(Vec3::new(t.sin(), t.cos(), 0.0), Vec3::ZERO, 0.9);
        let t2 = 30f32.to_radians();
        let g2 = grasp(Vec3::new(t2.sin(), t2.cos(), 0.0), Vec3::ZERO, 0.2);
        // The closing line misses the walls entirely.
        let miss = grasp(Vec3::Y, Vec3::new(0.0, 0.0, 0.5), 1.0);
        let props = [g1, g2, miss];
        // Angle sums 80 and 60 degrees: neither passes 25.
        let run = |fallback| {
            let cfg = FilterConfig {
                fallback,
                theta_thre_rad: 25f32.to_radians(),
                ..FilterConfig::default()
            };
            normal_filter(&props, &points, normals.as_slice(), &cfg).unwrap()
        };
        let out = run(Fallback::SmallestAngleSum);
        assert!(out.verdicts[2].contacts.is_none() && !out.verdicts[2].feasible);
        assert_eq!(
            out.selection,
            Selection::Fallback {
                index: 1,
                rule: Fallback::SmallestAngleSum
            }
        );
        assert_eq!(run(Fallback::BestScore).selection.index(), Some(2));
        // The execution order starts with the selection and ranks the rest by the rule.
        for rule in [Fallback::SmallestAngleSum, Fallback::BestScore] {
            let out = run(rule);
            let order = out.execution_order(&props, rule);
            assert_eq!(order.first().copied(), out.selection.index(), "{rule:?}");
        }
        assert_eq!(
            run(Fallback::BestScore).execution_order(&props, Fallback::BestScore),
            [2, 0, 1]
        );
        assert_eq!(
            run(Fallback::SmallestAngleSum).execution_order(&props, Fallback::SmallestAngleSum),
            [1, 0, 2]
        );
        assert!(
            run(Fallback::NoGrasp)
                .execution_order(&props, Fallback::NoGrasp)
                .is_empty()
        );
        assert!(matches!(
            run(Fallback::NoGrasp).selection,
            Selection::NoGrasp { .. }
        ));
        // Without normals nothing has contacts.
        let none: [Vec3; 0] = [];
        let out = normal_filter(&props, &points, &none[..], &FilterConfig::default()).unwrap();
        assert!(out.verdicts.iter().all(|v| v.contacts.is_none()));
        let bad = FilterConfig {
            theta_thre_rad: f32::NAN,
            ..FilterConfig::default()
        };
        assert!(normal_filter(&props, &points, normals.as_slice(), &bad).is_err());
        let empty =
            normal_filter(&[], &points, normals.as_slice(), &FilterConfig::default()).unwrap();
        assert!(matches!(empty.selection, Selection::NoGrasp { .. }));
    }
}
