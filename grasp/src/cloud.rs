//! Point clouds, axis-aligned boxes, voxel downsampling and the KD-tree used for point queries.

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::slice::ParallelSliceMut;
use serde::{Deserialize, Serialize};

/// A point cloud in the world frame. `colours` and `normals`, when present, have one entry
/// per point. The proposal generator reads only `points`; the normal filter reads normals
/// through a [`crate::NormalSource`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PointCloud {
    /// Points (world frame, m), `[N]`.
    pub points: Vec<Vec3>,
    /// Optional sRGB colours, `[N]`.
    pub colours: Option<Vec<[u8; 3]>>,
    /// Optional unit normals (world frame, sign arbitrary), `[N]`.
    pub normals: Option<Vec<Vec3>>,
}

impl PointCloud {
    /// A cloud of bare points.
    pub fn from_points(points: Vec<Vec3>) -> Self {
        Self {
            points,
            colours: None,
            normals: None,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Mean of the points (`None` when empty).
    pub fn centroid(&self) -> Option<Vec3> {
        if self.points.is_empty() {
            return None;
        }
        let sum = self.points.iter().fold(Vec3::ZERO, |s, p| s + *p);
        Some(sum / self.points.len() as f32)
    }
}

/// Axis-aligned box (world frame, m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Smallest corner (m).
    pub min: Vec3,
    /// Largest corner (m).
    pub max: Vec3,
}

impl Aabb {
    /// Box of a set of points (`None` when empty).
    pub fn of_points(points: &[Vec3]) -> Option<Self> {
        let first = *points.first()?;
        let (min, max) = points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        Some(Self { min, max })
    }

    /// The box grown by `margin_m` on every side.
    pub fn inflated(&self, margin_m: f32) -> Self {
        Self {
            min: self.min - Vec3::splat(margin_m),
            max: self.max + Vec3::splat(margin_m),
        }
    }

    /// Whether a point is inside or on the box.
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Whether min <= max on every axis and all corners are finite.
    pub fn is_valid(&self) -> bool {
        self.min.is_finite() && self.max.is_finite() && self.min.cmple(self.max).all()
    }
}

/// Indices of one representative point per occupied voxel of edge `voxel_m`: the point
/// nearest to the voxel's mean. The result is sorted by voxel key (x, then y, then z), so it
/// does not depend on the input order within a voxel or on any hash order.
/// `voxel_m <= 0` keeps every point.
pub fn voxel_downsample(points: &[Vec3], voxel_m: f32) -> Vec<usize> {
    if voxel_m <= 0.0 || !voxel_m.is_finite() {
        return (0..points.len()).collect();
    }
    let inv = 1.0 / voxel_m;
    let mut keyed: Vec<([i32; 3], usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = (*p * inv).floor();
            ([k.x as i32, k.y as i32, k.z as i32], i)
        })
        .collect();
    // (key, index) pairs are unique, so the parallel unstable sort is deterministic.
    keyed.par_sort_unstable();
    let mut out = Vec::new();
    let mut start = 0;
    while start < keyed.len() {
        let key = keyed[start].0;
        let mut end = start;
        while end < keyed.len() && keyed[end].0 == key {
            end += 1;
        }
        let group = &keyed[start..end];
        let mean = group.iter().fold(Vec3::ZERO, |s, (_, i)| s + points[*i]) / group.len() as f32;
        let best = group
            .iter()
            .map(|(_, i)| *i)
            .min_by(|a, b| {
                points[*a]
                    .distance_squared(mean)
                    .total_cmp(&points[*b].distance_squared(mean))
                    .then(a.cmp(b))
            })
            .unwrap_or(group[0].1);
        out.push(best);
        start = end;
    }
    out
}

/// A KD-tree (kiddo's immutable tree, which accepts many points with equal coordinates,
/// as on a table plane) over a point set, returning indices into the slice it was built from.
pub struct PointIndex {
    tree: ImmutableKdTree<f32, 3>,
}

impl PointIndex {
    /// Builds the tree over `points`.
    pub fn new(points: &[Vec3]) -> Self {
        let coords: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        Self {
            tree: ImmutableKdTree::new_from_slice(&coords),
        }
    }

    /// Indices of the points within `radius_m` of `centre`, sorted ascending.
    pub fn within(&self, centre: Vec3, radius_m: f32) -> Vec<usize> {
        let mut out: Vec<usize> = self
            .tree
            .within_unsorted::<SquaredEuclidean>(&centre.to_array(), radius_m * radius_m)
            .into_iter()
            .map(|n| n.item as usize)
            .collect();
        out.sort_unstable();
        out
    }

    /// Indices of the points within `radius_m` of `centre`, in the tree's (deterministic)
    /// order: for order-independent reductions in hot loops.
    pub fn within_unsorted(&self, centre: Vec3, radius_m: f32) -> impl Iterator<Item = usize> {
        self.tree
            .within_unsorted::<SquaredEuclidean>(&centre.to_array(), radius_m * radius_m)
            .into_iter()
            .map(|n| n.item as usize)
    }

    /// Index of the nearest point and its distance (m), `None` for an empty tree.
    pub fn nearest(&self, p: Vec3) -> Option<(usize, f32)> {
        if self.tree.size() == 0 {
            return None;
        }
        let n = self.tree.nearest_one::<SquaredEuclidean>(&p.to_array());
        Some((n.item as usize, n.distance.sqrt()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_downsample_keeps_one_per_voxel_in_key_order() {
        let pts = vec![
            Vec3::new(0.011, 0.0, 0.0),
            Vec3::new(0.001, 0.001, 0.0),
            Vec3::new(0.002, 0.002, 0.0),
            Vec3::new(0.0015, 0.0015, 0.0),
        ];
        let keep = voxel_downsample(&pts, 0.01);
        assert_eq!(keep, vec![3, 0]);
    }

    #[test]
    fn index_accepts_a_plane_of_equal_coordinates() {
        let pts: Vec<Vec3> = (0..4000)
            .map(|i| Vec3::new((i % 64) as f32 * 0.001, (i / 64) as f32 * 0.001, 0.0))
            .collect();
        let index = PointIndex::new(&pts);
        assert_eq!(index.within(Vec3::new(0.01, 0.01, 0.0), 0.0015).len(), 9);
    }

    #[test]
    fn index_within_matches_brute_force() {
        let pts: Vec<Vec3> = (0..500)
            .map(|i| {
                let f = |k: u32| ((i * 7919 + k * 104729) % 997) as f32 / 997.0;
                Vec3::new(f(1), f(2), f(3)) * 0.2
            })
            .collect();
        let index = PointIndex::new(&pts);
        let c = Vec3::splat(0.1);
        let brute: Vec<usize> = (0..pts.len())
            .filter(|i| pts[*i].distance_squared(c) <= 0.05 * 0.05)
            .collect();
        assert_eq!(index.within(c, 0.05), brute);
        let (i, d) = index.nearest(c).unwrap();
        let best = (0..pts.len())
            .min_by(|a, b| pts[*a].distance(c).total_cmp(&pts[*b].distance(c)))
            .unwrap();
        assert_eq!(i, best);
        assert!((d - pts[best].distance(c)).abs() < 1e-6);
    }
}
