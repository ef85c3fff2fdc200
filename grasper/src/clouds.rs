//! Object and scene clouds for grasping (paper Sec. III-C-3, Table II).
//!
//! For a query on a field (`ours`, its ablations, `lerf`), the object cloud is the >= 0.85
//! relevance mask of every Scan view back-projected with the RENDERED depth (the expected
//! depth divided by the accumulated alpha, pixels with alpha >= 0.9 only, the mask eroded by
//! [`CLOUD_ERODE_PX`]), with the rendered
//! normals (renormalised) and colours, plus its box and convex hull; the scene cloud is the
//! Gaussian centres. For `lseg`, the LSeg mask of each Scan view back-projected with the
//! MEASURED depth (no normals: a per-view method has none of its own).

use glam::{Vec3, Vec4};
use perception::{DenseFeatures, Embedding};
use scenes::frame::Frame;
use serde::{Deserialize, Serialize};
use splat::{Camera, Channel, ChannelSet, Rasterizer, RenderOutput};

use crate::baselines::{back_project_measured, lseg_relevance};
use crate::error::Result;
use crate::query::{Localisation3d, QueryConfig, QueryEngine, TextQuery, localise_points};

/// The mask is eroded by this many pixels before back-projection: the short-trained geometry
/// blurs silhouettes, so the mask's outer 1-3 px ring is halo on the neighbouring surface.
pub const CLOUD_ERODE_PX: u32 = 2;

/// An object cloud and its scene context.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectCloud {
    /// Object points (m, world).
    pub points_world: Vec<Vec3>,
    /// Unit normals per point (world), empty when the method has none.
    pub normals_world: Vec<Vec3>,
    /// Colours per point in [0, 1], empty when not rendered.
    pub colours: Vec<Vec3>,
    /// Box and hull of the points after outlier removal (or why empty).
    pub localisation: Localisation3d,
    /// Scene cloud for collision context: the Gaussian centres (fields) or the measured
    /// points of the scan views (lseg).
    pub scene_points_world: Vec<Vec3>,
}

/// The object clouds of a set of queries on one field, from a set of scan cameras, built in
/// ONE pass over the cameras: each camera's text-independent query cache and its rendered
/// colour, depth, normals and alpha are built once and dropped before the next camera, so
/// memory does not grow with the number of cameras (the cache of a 320 x 240 camera holds a
/// 128-d pre-activation per pixel, and LERF's adds 30 scales). Every query's points are
/// gathered camera by camera in camera order, exactly as one query alone would gather them.
pub struct FieldClouds<'e> {
    engine: &'e QueryEngine<'e>,
    cameras: Vec<Camera>,
    /// Per built query: its text, its cloud and the seconds of its own part of the pass (its
    /// relevance maps, masks, back-projection and localisation; not the shared caches and
    /// renders).
    built: Vec<(String, ObjectCloud, f64)>,
}

impl<'e> FieldClouds<'e> {
    /// The clouds of `queries` (duplicates built once) on `engine`'s field from `cameras`.
    pub fn build(
        engine: &'e QueryEngine<'e>,
        cameras: &[Camera],
        queries: &[TextQuery],
    ) -> Result<Self> {
        let mut unique: Vec<&TextQuery> = Vec::new();
        for q in queries {
            if !unique.iter().any(|u| u.text == q.text) {
                unique.push(q);
            }
        }
        let (clouds, own) = clouds_pass(engine, cameras, &unique)?;
        let built = unique
            .iter()
            .zip(clouds)
            .zip(own)
            .map(|((q, c), s)| (q.text.clone(), c, s))
            .collect();
        Ok(Self {
            engine,
            cameras: cameras.to_vec(),
            built,
        })
    }

    /// The field's query engine.
    pub fn engine(&self) -> &'e QueryEngine<'e> {
        self.engine
    }

    /// The cloud of `q`: the one built for its text, else computed now by another pass over
    /// the cameras (the same values, at the cost of rebuilding every camera's cache).
    pub fn cloud(&self, q: &TextQuery) -> Result<ObjectCloud> {
        match self.built.iter().find(|b| b.0 == q.text) {
            Some(b) => Ok(b.1.clone()),
            None => field_object_cloud(self.engine, &self.cameras, q),
        }
    }

    /// Seconds of the built query `text`'s own part of the pass (0 when it was not built).
    pub fn query_seconds(&self, text: &str) -> f64 {
        self.built.iter().find(|b| b.0 == text).map_or(0.0, |b| b.2)
    }
}

/// One pass over `cameras` for `queries`: their clouds and each query's own seconds.
fn clouds_pass(
    engine: &QueryEngine<'_>,
    cameras: &[Camera],
    queries: &[&TextQuery],
) -> Result<(Vec<ObjectCloud>, Vec<f64>)> {
    let field = &engine.feature_field().field;
    let rast = engine.backend();
    let ch = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    let thr = engine.config.threshold;
    let mut gathered: Vec<Gathered> = queries.iter().map(|_| Gathered::default()).collect();
    let mut seconds = vec![0.0; queries.len()];
    for cam in cameras {
        let cache = engine.view_cache(cam)?;
        let (render, _) = rast.forward(field, cam, ch)?;
        for ((q, g), secs) in queries.iter().zip(&mut gathered).zip(&mut seconds) {
            let started = std::time::Instant::now();
            let map = engine.relevance_map(&cache, q)?;
            g.add_view(cam, &render, &map.relevance, thr);
            *secs += started.elapsed().as_secs_f64();
        }
    }
    let scene_points_world: Vec<Vec3> = field.means.chunks_exact(3).map(Vec3::from_slice).collect();
    let clouds = gathered
        .into_iter()
        .zip(&mut seconds)
        .map(|(g, secs)| {
            let started = std::time::Instant::now();
            let localisation = localise_points(&g.points, &engine.config);
            *secs += started.elapsed().as_secs_f64();
            ObjectCloud {
                points_world: g.points,
                normals_world: g.normals,
                colours: g.colours,
                localisation,
                scene_points_world: scene_points_world.clone(),
            }
        })
        .collect();
    Ok((clouds, seconds))
}

/// One query's points, normals and colours gathered over the cameras so far.
#[derive(Default)]
struct Gathered {
    points: Vec<Vec3>,
    normals: Vec<Vec3>,
    colours: Vec<Vec3>,
}

impl Gathered {
    /// Adds one camera's pixels at or above `thr` (and with alpha >= 0.9, the mask eroded by
    /// [`CLOUD_ERODE_PX`]), back-projected with the rendered depth.
    fn add_view(&mut self, cam: &Camera, out: &RenderOutput, relevance: &[f32], thr: f32) {
        let world_from_camera = cam.world_from_camera();
        let w = cam.width as usize;
        let mask = perception::Mask::from_fn(cam.width, cam.height, |p| {
            relevance[p] >= thr && out.alpha[p] >= 0.9
        })
        .erode(CLOUD_ERODE_PX);
        for p in mask.indices() {
            let a = out.alpha[p];
            let z = out.depth[p] / a;
            let (u, v) = ((p % w) as f32 + 0.5, (p / w) as f32 + 0.5);
            let c = Vec4::new((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z, 1.0);
            self.points.push((world_from_camera * c).truncate());
            let n = Vec3::from_slice(&out.normal[3 * p..3 * p + 3]);
            self.normals.push(n.try_normalize().unwrap_or(Vec3::Z));
            self.colours
                .push(Vec3::from_slice(&out.rgb[3 * p..3 * p + 3]) / a);
        }
    }
}

/// The object cloud of a query on a feature field, from the scan cameras.
pub fn field_object_cloud(
    engine: &QueryEngine<'_>,
    scan_cameras: &[Camera],
    q: &TextQuery,
) -> Result<ObjectCloud> {
    let (mut clouds, _) = clouds_pass(engine, scan_cameras, &[q])?;
    Ok(clouds.remove(0))
}

/// The `lseg` object cloud: each scan view's LSeg mask back-projected with its measured depth.
pub fn lseg_object_cloud(
    scans: &[(&Frame, &DenseFeatures)],
    q: &TextQuery,
    canonical: &[Embedding],
    config: &QueryConfig,
) -> ObjectCloud {
    let mut points = Vec::new();
    let mut scene = Vec::new();
    for (frame, dense) in scans {
        let map = lseg_relevance(dense, q, canonical, config.temperature);
        points.extend(back_project_measured(frame, &map.mask(config.threshold)));
        let all = vec![true; frame.depth_m.len()];
        scene.extend(back_project_measured(frame, &all).into_iter().step_by(16));
    }
    let localisation = localise_points(&points, config);
    ObjectCloud {
        points_world: points,
        normals_world: Vec::new(),
        colours: Vec::new(),
        localisation,
        scene_points_world: scene,
    }
}
