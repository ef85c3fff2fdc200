//! Analytic two-contact force closure with Coulomb friction, and grasp contacts on a true mesh.
//!
//! Two point contacts with friction coefficient mu are in force closure when the line through
//! them lies inside both friction cones: each inward contact normal is within atan(mu) of the
//! line towards the other contact (Nguyen 1988; the Dex-Net sampler's test).

use glam::Vec3;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use serde::{Deserialize, Serialize};

use crate::Grasp;

/// A contact point with its outward unit surface normal (world frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// Contact point (m).
    pub point: Vec3,
    /// Outward unit surface normal.
    pub normal: Vec3,
}

/// Angle between the inward normal at `c` and the direction from `c` to `other` (rad).
pub fn cone_angle_rad(c: &Contact, other: Vec3) -> f32 {
    let line = (other - c.point).normalize_or_zero();
    (-c.normal)
        .normalize_or_zero()
        .dot(line)
        .clamp(-1.0, 1.0)
        .acos()
}

/// Two-contact force closure with friction coefficient `mu` (outward normals).
/// Coincident contacts are never in closure.
pub fn force_closure(c1: &Contact, c2: &Contact, mu: f32) -> bool {
    if c1.point.distance(c2.point) < 1e-6 {
        return false;
    }
    let half_angle = mu.max(0.0).atan();
    cone_angle_rad(c1, c2.point) <= half_angle && cone_angle_rad(c2, c1.point) <= half_angle
}

/// Where the closing line of `grasp` first meets `mesh` (world-frame vertices) from each
/// side: rays from just outside the opened pads (`width/2 + 5 mm` from the centre) towards
/// the centre and beyond. `None` when either ray misses. Returns the contacts on the -y and
/// +y sides, with the mesh's outward face normals.
pub fn mesh_contacts(mesh: &TriMesh, grasp: &Grasp) -> Option<[Contact; 2]> {
    let y = grasp.closing();
    let reach = 0.5 * grasp.width_m + 0.005;
    let cast = |dir: Vec3| {
        let origin = grasp.translation - dir * reach;
        let ray = Ray::new(origin, dir);
        mesh.cast_local_ray_and_get_normal(&ray, 2.0 * reach, false)
            .map(|hit| Contact {
                point: ray.point_at(hit.time_of_impact),
                // Face normals of a closed counter-clockwise mesh point outward; orient them
                // against the ray in case the hit is on an inward-facing side.
                normal: if hit.normal.dot(dir) > 0.0 {
                    -hit.normal
                } else {
                    hit.normal
                },
            })
    };
    Some([cast(y)?, cast(-y)?])
}

/// Force closure of `grasp` on the true mesh ([`mesh_contacts`] then [`force_closure`]);
/// `false` when the closing line misses the mesh.
pub fn grasp_force_closure_on_mesh(mesh: &TriMesh, grasp: &Grasp, mu: f32) -> bool {
    mesh_contacts(mesh, grasp).is_some_and(|[a, b]| force_closure(&a, &b, mu))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn antipodal_pair_closes_and_tilted_pair_needs_friction() {
        let a = Contact {
            point: Vec3::new(0.0, -0.02, 0.0),
            normal: -Vec3::Y,
        };
        let b = Contact {
            point: Vec3::new(0.0, 0.02, 0.0),
            normal: Vec3::Y,
        };
        assert!(force_closure(&a, &b, 0.0));
        // Tilt one normal by 30 degrees: needs mu >= tan(30) = 0.577.
        let t = 30f32.to_radians();
        let b2 = Contact {
            normal: Vec3::new(t.sin(), t.cos(), 0.0),
            ..b
        };
        assert!(!force_closure(&a, &b2, 0.5));
        assert!(force_closure(&a, &b2, 0.6));
        // Normals pointing the wrong way (pushing apart) never close.
        let a_bad = Contact {
            normal: Vec3::Y,
            ..a
        };
        assert!(!force_closure(&a_bad, &b, 10.0));
        assert!(!force_closure(&a, &a, 1.0));
    }
}
