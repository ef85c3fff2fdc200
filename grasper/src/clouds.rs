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
use crate::query::{
    Localisation3d, QueryConfig, QueryEngine, TextQuery, ViewCache, localise_points,
};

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

/// The text-independent part of an object cloud for one scan camera: the query cache of the
/// camera and its rendered colour, depth, normals and alpha. Build these once per field and
/// camera ([`cloud_views`]) and reuse them for every query.
pub struct CloudView {
    camera: Camera,
    cache: ViewCache,
    render: RenderOutput,
}

impl CloudView {
    /// Bytes held (query cache plus renders).
    pub fn memory_bytes(&self) -> usize {
        self.cache.memory_bytes()
            + 4 * (self.render.rgb.len()
                + self.render.depth.len()
                + self.render.normal.len()
                + self.render.alpha.len())
    }
}

/// The [`CloudView`]s of a field for the given cameras.
pub fn cloud_views(engine: &QueryEngine<'_>, cameras: &[Camera]) -> Result<Vec<CloudView>> {
    let field = &engine.feature_field().field;
    let rast = engine.backend();
    let ch = ChannelSet::of(&[Channel::Rgb, Channel::Depth, Channel::Normal]);
    cameras
        .iter()
        .map(|cam| {
            let cache = engine.view_cache(cam)?;
            let (render, _) = rast.forward(field, cam, ch)?;
            Ok(CloudView {
                camera: *cam,
                cache,
                render,
            })
        })
        .collect()
}

/// The object cloud of a query on a feature field, from the scan cameras.
pub fn field_object_cloud(
    engine: &QueryEngine<'_>,
    scan_cameras: &[Camera],
    q: &TextQuery,
) -> Result<ObjectCloud> {
    let views = cloud_views(engine, scan_cameras)?;
    field_object_cloud_cached(engine, &views, q)
}

/// [`field_object_cloud`] from precomputed [`CloudView`]s of the same engine.
pub fn field_object_cloud_cached(
    engine: &QueryEngine<'_>,
    views: &[CloudView],
    q: &TextQuery,
) -> Result<ObjectCloud> {
    let field = &engine.feature_field().field;
    let (mut points, mut normals, mut colours) = (Vec::new(), Vec::new(), Vec::new());
    for view in views {
        let (cam, out) = (&view.camera, &view.render);
        let map = engine.relevance_map(&view.cache, q)?;
        let world_from_camera = cam.world_from_camera();
        let w = cam.width as usize;
        let thr = engine.config.threshold;
        let mask = perception::Mask::from_fn(cam.width, cam.height, |p| {
            map.relevance[p] >= thr && out.alpha[p] >= 0.9
        })
        .erode(CLOUD_ERODE_PX);
        for p in mask.indices() {
            let a = out.alpha[p];
            let z = out.depth[p] / a;
            let (u, v) = ((p % w) as f32 + 0.5, (p / w) as f32 + 0.5);
            let c = Vec4::new((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z, 1.0);
            points.push((world_from_camera * c).truncate());
            let n = Vec3::from_slice(&out.normal[3 * p..3 * p + 3]);
            normals.push(n.try_normalize().unwrap_or(Vec3::Z));
            colours.push(Vec3::from_slice(&out.rgb[3 * p..3 * p + 3]) / a);
        }
    }
    let localisation = localise_points(&points, &engine.config);
    let scene_points_world = field.means.chunks_exact(3).map(Vec3::from_slice).collect();
    Ok(ObjectCloud {
        points_world: points,
        normals_world: normals,
        colours,
        localisation,
        scene_points_world,
    })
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
