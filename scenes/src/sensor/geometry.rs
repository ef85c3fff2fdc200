//! Render geometry: objects as world-frame triangle meshes with a material, and the
//! conversion of a [`Scene`] (table, floor and catalogue objects) into a [`RenderScene`].

use glam::{Mat4, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::catalogue::{Catalogue, Closure, SurfaceKind, Texture};
use crate::frame::BACKGROUND_INSTANCE;
use crate::mesh::TriMesh;
use crate::rng::stable_hash_str;
use crate::scene::Scene;

use super::SensorError;

/// How the albedo of a surface point is computed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Albedo {
    /// A catalogue colour with its procedural texture over the mesh uvs (linear RGB in [0, 1]).
    Textured {
        /// Base colour, linear RGB in [0, 1].
        base_colour: [f32; 3],
        /// Procedural texture over the mesh uvs.
        texture: Texture,
    },
    /// Wood-like grain for the table: bands along uv.x (uvs in metres) distorted by value noise.
    Wood {
        /// Light wood colour, linear RGB in [0, 1].
        light: [f32; 3],
        /// Dark grain colour, linear RGB in [0, 1].
        dark: [f32; 3],
        /// Grain bands per metre along uv.x.
        bands_per_m: f32,
    },
}

/// Surface appearance of one render object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Albedo model.
    pub albedo: Albedo,
    /// Specular strength in [0, 1] (catalogue `specular`; 0.05 for the table).
    pub specular: f32,
    /// How the surface behaves for the stereo depth camera.
    pub surface: SurfaceKind,
}

/// The standard table wood.
pub fn table_material() -> Material {
    Material {
        albedo: Albedo::Wood {
            light: [0.50, 0.32, 0.17],
            dark: [0.30, 0.17, 0.08],
            bands_per_m: 35.0,
        },
        specular: 0.05,
        surface: SurfaceKind::Diffuse,
    }
}

/// The standard floor: plain grey concrete.
pub fn floor_material() -> Material {
    Material {
        albedo: Albedo::Textured {
            base_colour: [0.22, 0.22, 0.24],
            texture: Texture::Speckle {
                frequency: 40.0,
                amplitude: 0.15,
            },
        },
        specular: 0.0,
        surface: SurfaceKind::Diffuse,
    }
}

/// One object to render: a mesh already in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderObject {
    /// Instance id written to the instance image (0 = table / background).
    pub instance_id: u16,
    /// The mesh in the world frame (positions in m, unit normals).
    pub mesh_world: TriMesh,
    /// Appearance.
    pub material: Material,
    /// Closed meshes are back-face culled; open ones are rendered two-sided.
    pub closure: Closure,
}

impl RenderObject {
    /// Places an object-frame mesh in the world with a rigid `world_from_object` transform,
    /// validating the mesh (array lengths, index range, finite values).
    pub fn new(
        instance_id: u16,
        mesh: &TriMesh,
        world_from_object: Mat4,
        material: Material,
        closure: Closure,
    ) -> Result<Self, SensorError> {
        let name = format!("instance {instance_id}");
        validate_mesh(&name, mesh)?;
        if !world_from_object.is_finite() {
            return Err(SensorError::InvalidMesh {
                name,
                reason: "world_from_object is not finite".into(),
            });
        }
        let mesh_world = TriMesh {
            positions: mesh
                .positions
                .iter()
                .map(|p| world_from_object.transform_point3(*p))
                .collect(),
            normals: mesh
                .normals
                .iter()
                .map(|n| {
                    world_from_object
                        .transform_vector3(*n)
                        .try_normalize()
                        .unwrap_or(Vec3::Z)
                })
                .collect(),
            uvs: mesh.uvs.clone(),
            triangles: mesh.triangles.clone(),
        };
        Ok(Self {
            instance_id,
            mesh_world,
            material,
            closure,
        })
    }
}

fn validate_mesh(name: &str, mesh: &TriMesh) -> Result<(), SensorError> {
    let bad = |reason: String| {
        Err(SensorError::InvalidMesh {
            name: name.to_string(),
            reason,
        })
    };
    let v = mesh.positions.len();
    if mesh.normals.len() != v || mesh.uvs.len() != v {
        return bad(format!(
            "{v} positions but {} normals and {} uvs",
            mesh.normals.len(),
            mesh.uvs.len()
        ));
    }
    if let Some(t) = mesh
        .triangles
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= v))
    {
        return bad(format!("triangle {t:?} indexes past {v} vertices"));
    }
    if mesh.positions.iter().any(|p| !p.is_finite()) || mesh.normals.iter().any(|n| !n.is_finite())
    {
        return bad("non-finite position or normal".into());
    }
    Ok(())
}

/// Everything the sensor draws for one scene.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderScene {
    /// Stable key of the scene for the noise streams (`rng_for(seed, "sensor", &[key, view])`).
    pub key: u64,
    /// Objects, drawn in this order (ties in depth keep the earlier one).
    pub objects: Vec<RenderObject>,
}

/// How far below the table top the floor is drawn (m): a standard 0.75 m desk.
pub const FLOOR_BELOW_TABLE_TOP_M: f32 = 0.75;
/// Side of the square floor patch around the table (m).
pub const FLOOR_SIZE_M: f32 = 6.0;

impl RenderScene {
    /// A scene of the given objects with key `key`.
    pub fn new(key: u64, objects: Vec<RenderObject>) -> Self {
        Self { key, objects }
    }

    /// The render scene of a [`Scene`]: the table as a wooden box (instance 0), a grey floor
    /// [`FLOOR_BELOW_TABLE_TOP_M`] below the top (instance 0), and every placed object with
    /// its catalogue mesh and material. The key is the stable hash of the scene name.
    ///
    /// Fails if an object's type is not in the catalogue, or its mesh is empty or invalid.
    pub fn from_scene(scene: &Scene, catalogue: &Catalogue) -> Result<Self, SensorError> {
        let mut objects = Vec::with_capacity(scene.objects.len() + 2);
        objects.extend(table_objects(scene));
        for placed in &scene.objects {
            let Some(ty) = catalogue.types.iter().find(|t| t.name == placed.type_name) else {
                return Err(SensorError::UnknownType {
                    scene: scene.name.clone(),
                    type_name: placed.type_name.clone(),
                });
            };
            let mesh = ty.mesh();
            if mesh.triangles.is_empty() {
                return Err(SensorError::InvalidMesh {
                    name: ty.name.clone(),
                    reason: "the catalogue mesh has no triangles".into(),
                });
            }
            let material = Material {
                albedo: Albedo::Textured {
                    base_colour: ty.base_colour,
                    texture: ty.texture,
                },
                specular: ty.specular,
                surface: ty.surface,
            };
            let object = RenderObject::new(
                placed.instance_id,
                &mesh,
                placed.world_from_object,
                material,
                ty.closure,
            )
            .map_err(|e| match e {
                SensorError::InvalidMesh { reason, .. } => SensorError::InvalidMesh {
                    name: ty.name.clone(),
                    reason,
                },
                other => other,
            })?;
            objects.push(object);
        }
        Ok(Self::new(stable_hash_str(&scene.name), objects))
    }
}

/// The table box and the floor quad of a scene (both instance 0).
fn table_objects(scene: &Scene) -> [RenderObject; 2] {
    let t = &scene.table;
    let size = Vec3::new(t.size_m.x, t.size_m.y, t.thickness_m.max(1e-3));
    let mut table = box_mesh(size);
    // Box base at z = 0 in its frame: shift so the top is at z = 0, then place.
    let world_from_table = Mat4::from_translation(t.top_centre_world - Vec3::new(0.0, 0.0, size.z));
    for (p, uv) in table.positions.iter().zip(table.uvs.iter_mut()) {
        let w = world_from_table.transform_point3(*p);
        *uv = Vec2::new(w.x, w.y);
    }
    let floor_z = t.top_z_m() - FLOOR_BELOW_TABLE_TOP_M;
    let c = t.top_centre_world;
    let h = FLOOR_SIZE_M / 2.0;
    let floor = TriMesh {
        positions: vec![
            Vec3::new(c.x - h, c.y - h, floor_z),
            Vec3::new(c.x + h, c.y - h, floor_z),
            Vec3::new(c.x + h, c.y + h, floor_z),
            Vec3::new(c.x - h, c.y + h, floor_z),
        ],
        normals: vec![Vec3::Z; 4],
        uvs: vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(0.0, 1.0),
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    // Meshes built here are valid by construction, so the checks in `new` are skipped.
    [
        RenderObject {
            instance_id: BACKGROUND_INSTANCE,
            mesh_world: TriMesh {
                positions: table
                    .positions
                    .iter()
                    .map(|p| world_from_table.transform_point3(*p))
                    .collect(),
                ..table
            },
            material: table_material(),
            closure: Closure::Watertight,
        },
        RenderObject {
            instance_id: BACKGROUND_INSTANCE,
            mesh_world: floor,
            material: floor_material(),
            closure: Closure::Open,
        },
    ]
}

/// A UV sphere of the given radius (m) resting on z = 0 (centre at z = radius), with smooth
/// normals and (longitude, latitude) uvs; `rings` x `segments` quads, fans at the poles.
pub fn sphere_mesh(radius_m: f32, rings: u32, segments: u32) -> TriMesh {
    let mut m = TriMesh::default();
    for r in 0..=rings {
        let theta = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..=segments {
            let phi = std::f32::consts::TAU * s as f32 / segments as f32;
            let n = Vec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            m.positions
                .push(n * radius_m + Vec3::new(0.0, 0.0, radius_m));
            m.normals.push(n);
            m.uvs.push(Vec2::new(
                s as f32 / segments as f32,
                r as f32 / rings as f32,
            ));
        }
    }
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let (a, b, c, d) = (
                r * row + s,
                r * row + s + 1,
                (r + 1) * row + s,
                (r + 1) * row + s + 1,
            );
            if r > 0 {
                m.triangles.push([a, c, b]);
            }
            if r + 1 < rings {
                m.triangles.push([b, c, d]);
            }
        }
    }
    m
}

/// A closed axis-aligned box of the given size (m), centred on the z axis with its base at
/// z = 0 (the mesh convention), with per-face normals and per-face uvs in [0, 1]^2.
pub fn box_mesh(size_m: Vec3) -> TriMesh {
    let h = Vec3::new(size_m.x / 2.0, size_m.y / 2.0, size_m.z);
    let mut mesh = TriMesh::default();
    // (normal, u axis, v axis): u x v = normal so the quads are counter-clockwise from outside.
    let faces = [
        (Vec3::X, Vec3::Y, Vec3::Z),
        (-Vec3::X, Vec3::Z, Vec3::Y),
        (Vec3::Y, Vec3::Z, Vec3::X),
        (-Vec3::Y, Vec3::X, Vec3::Z),
        (Vec3::Z, Vec3::X, Vec3::Y),
        (-Vec3::Z, Vec3::Y, Vec3::X),
    ];
    let centre = Vec3::new(0.0, 0.0, h.z / 2.0);
    let half = Vec3::new(h.x, h.y, h.z / 2.0);
    for (n, u, v) in faces {
        let base = mesh.positions.len() as u32;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = centre + (n + su * u + sv * v) * half;
            mesh.positions.push(p);
            mesh.normals.push(n);
            mesh.uvs.push(Vec2::new((su + 1.0) / 2.0, (sv + 1.0) / 2.0));
        }
        mesh.triangles
            .extend_from_slice(&[[base, base + 1, base + 2], [base, base + 2, base + 3]]);
    }
    mesh
}

/// A closed cylinder of the given radius and length (m) along the z axis with its base at
/// z = 0 (the mesh convention): `segments` side quads with smooth normals and flat caps,
/// uvs (angle, height) on the side and the unit disc mapped to [0, 1]^2 on the caps.
pub fn cylinder_mesh(radius_m: f32, length_m: f32, segments: u32) -> TriMesh {
    let segments = segments.max(3);
    let mut m = TriMesh::default();
    let ring = |s: u32| {
        let phi = std::f32::consts::TAU * s as f32 / segments as f32;
        Vec2::new(phi.cos(), phi.sin())
    };
    // Side: two vertices per segment boundary (bottom, top), the seam duplicated for the uvs.
    for s in 0..=segments {
        let c = ring(s);
        let n = Vec3::new(c.x, c.y, 0.0);
        for (k, z) in [0.0, length_m].into_iter().enumerate() {
            m.positions
                .push(Vec3::new(radius_m * c.x, radius_m * c.y, z));
            m.normals.push(n);
            m.uvs.push(Vec2::new(s as f32 / segments as f32, k as f32));
        }
    }
    for s in 0..segments {
        let (b0, t0, b1, t1) = (2 * s, 2 * s + 1, 2 * s + 2, 2 * s + 3);
        m.triangles.push([b0, b1, t1]);
        m.triangles.push([b0, t1, t0]);
    }
    // Caps: a centre vertex and a ring each, fans wound outward.
    for (z, n) in [(0.0, -Vec3::Z), (length_m, Vec3::Z)] {
        let centre = m.positions.len() as u32;
        m.positions.push(Vec3::new(0.0, 0.0, z));
        m.normals.push(n);
        m.uvs.push(Vec2::splat(0.5));
        for s in 0..segments {
            let c = ring(s);
            m.positions
                .push(Vec3::new(radius_m * c.x, radius_m * c.y, z));
            m.normals.push(n);
            m.uvs.push(0.5 * (c + Vec2::ONE));
        }
        for s in 0..segments {
            let (a, b) = (centre + 1 + s, centre + 1 + (s + 1) % segments);
            if n.z > 0.0 {
                m.triangles.push([centre, a, b]);
            } else {
                m.triangles.push([centre, b, a]);
            }
        }
    }
    m
}
