//! Noisy object and scene clouds sampled from `scenes` ground-truth meshes, shared by the
//! `mesh_theta_sweep` example and the `propose` bench.

#![allow(dead_code)]

use glam::Vec3;
use grasp::{Aabb, PointCloud};
use parry3d::shape::TriMesh as ParryMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scenes::{Catalogue, Scene};

/// Noise of the sampled clouds.
#[derive(Clone, Copy, Debug)]
pub struct CloudNoise {
    /// Point position noise, per axis (m).
    pub position_sigma_m: f32,
    /// Normal noise: isotropic Gaussian added to the unit normal before renormalising.
    pub normal_sigma: f32,
    /// Object surface density (points per m^2).
    pub object_density_per_m2: f32,
    /// Table point spacing (m).
    pub table_spacing_m: f32,
}

impl Default for CloudNoise {
    fn default() -> Self {
        Self {
            position_sigma_m: 0.001,
            normal_sigma: 0.15,
            object_density_per_m2: 250_000.0,
            table_spacing_m: 0.004,
        }
    }
}

/// One object of a scene with its clouds.
pub struct ObjectClouds {
    /// Catalogue type name.
    pub type_name: String,
    /// Instance id in the scene.
    pub instance_id: u16,
    /// Object cloud with noisy normals (visible surfaces only).
    pub object: PointCloud,
    /// Object box (from the cloud).
    pub object_box: Aabb,
    /// Ground-truth mesh in the world frame.
    pub mesh: ParryMesh,
    /// Friction coefficient of the type.
    pub friction: f32,
}

fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = 1.0 - rng.random::<f32>();
    let u2: f32 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
}

fn gauss3(rng: &mut ChaCha8Rng) -> Vec3 {
    Vec3::new(gauss(rng), gauss(rng), gauss(rng))
}

/// Area-weighted samples on a world-frame mesh with its face normals; drops points the scan
/// views cannot see (on the table or facing down).
fn sample_mesh(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    noise: &CloudNoise,
    rng: &mut ChaCha8Rng,
) -> (Vec<Vec3>, Vec<Vec3>) {
    let areas: Vec<f32> = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize]);
            0.5 * (b - a).cross(c - a).length()
        })
        .collect();
    let total: f32 = areas.iter().sum();
    let count = ((total * noise.object_density_per_m2) as usize).clamp(500, 40_000);
    let mut cumulative = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a;
        cumulative.push(acc);
    }
    let mut points = Vec::with_capacity(count);
    let mut normals = Vec::with_capacity(count);
    for _ in 0..count {
        let r = rng.random::<f32>() * total;
        let ti = cumulative
            .partition_point(|c| *c < r)
            .min(triangles.len() - 1);
        let [a, b, c] = triangles[ti].map(|i| positions[i as usize]);
        let (mut u, mut v) = (rng.random::<f32>(), rng.random::<f32>());
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        let p = a + (b - a) * u + (c - a) * v;
        let Some(n) = (b - a).cross(c - a).try_normalize() else {
            continue;
        };
        if p.z < 0.002 || n.z < -0.3 {
            continue;
        }
        points.push(p + gauss3(rng) * noise.position_sigma_m);
        let noisy = (n + gauss3(rng) * noise.normal_sigma)
            .try_normalize()
            .unwrap_or(n);
        normals.push(noisy);
    }
    (points, normals)
}

/// Clouds for every object of `scene`, plus the scene cloud (table around the objects and
/// every object's visible surface).
pub fn scene_clouds(
    scene: &Scene,
    catalogue: &Catalogue,
    noise: &CloudNoise,
    seed: u64,
) -> (Vec<ObjectClouds>, Vec<Vec3>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut objects = Vec::new();
    let mut scene_points = Vec::new();
    for placed in &scene.objects {
        let Some(ty) = catalogue.get(&placed.type_name) else {
            continue;
        };
        let mesh = ty.mesh();
        let world: Vec<Vec3> = mesh
            .positions
            .iter()
            .map(|p| placed.world_from_object.transform_point3(*p))
            .collect();
        let (points, normals) = sample_mesh(&world, &mesh.triangles, noise, &mut rng);
        scene_points.extend_from_slice(&points);
        let Some(object_box) = Aabb::of_points(&points) else {
            continue;
        };
        let Ok(parry_mesh) = ParryMesh::new(world, mesh.triangles.clone()) else {
            continue;
        };
        objects.push(ObjectClouds {
            type_name: placed.type_name.clone(),
            instance_id: placed.instance_id,
            object: PointCloud {
                points,
                colours: None,
                normals: Some(normals),
            },
            object_box,
            mesh: parry_mesh,
            friction: ty.friction,
        });
    }
    // Table points within 0.25 m of any object, on z = 0 with depth noise.
    let s = noise.table_spacing_m;
    let (x0, x1, y0, y1) = (0.05f32, 0.75f32, -0.70f32, 0.70f32);
    let nx = ((x1 - x0) / s) as i32;
    let ny = ((y1 - y0) / s) as i32;
    let centres: Vec<Vec3> = objects
        .iter()
        .map(|o| 0.5 * (o.object_box.min + o.object_box.max))
        .collect();
    for i in 0..=nx {
        for j in 0..=ny {
            let p = Vec3::new(x0 + i as f32 * s, y0 + j as f32 * s, 0.0);
            if centres
                .iter()
                .any(|c| (c.truncate() - p.truncate()).length() < 0.25)
            {
                scene_points.push(p + Vec3::Z * gauss(&mut rng) * noise.position_sigma_m);
            }
        }
    }
    (objects, scene_points)
}
