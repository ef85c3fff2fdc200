//! What Tables II, III and the Fig. 5 picture share between an object cloud and the robot:
//! the proposals on the cloud, and their order under the normal-guided filter.

use anyhow::Context as _;
use grasp::{Aabb, FilterConfig, FilterOutcome, Grasp, PointCloud, normal_filter, propose};
use grasper::clouds::ObjectCloud;
use grasper::frames::camera_downsampled;
use robots::FailureReason;
use scenes::frame::Frame;
use scenes::rng::derive_seed;

use crate::stages::SceneInput;

/// Object clouds of the field methods are rendered at the scan resolution divided by this.
pub const CLOUD_DOWNSAMPLE: u32 = 2;

/// The cameras the field methods' object clouds are rendered from: `frames`' cameras at
/// [`CLOUD_DOWNSAMPLE`].
pub fn cloud_cameras(frames: &[&Frame]) -> Vec<splat::Camera> {
    frames
        .iter()
        .map(|f| camera_downsampled(&f.camera, CLOUD_DOWNSAMPLE))
        .collect()
}

/// Seed of Table II's proposal sampler for grasp `trial` of object `target` (Fig. 5 uses
/// trial 0's, so it shows what Table II's `ours` chose from).
pub fn proposal_seed(input: &SceneInput<'_, '_>, trial: u32, target: u16) -> u64 {
    derive_seed(
        input.seed,
        "table2-proposals",
        &[u64::from(input.index), u64::from(trial), u64::from(target)],
    )
}

/// Whether the catalogue type `name` fits the 2F-85 (the objects Tables II and III grasp).
pub fn is_graspable(input: &SceneInput<'_, '_>, name: &str) -> bool {
    input
        .catalogue
        .get(name)
        .is_some_and(|t| t.graspability == scenes::catalogue::Graspability::Graspable)
}

/// The scene's graspable objects (instance id, type name), in scene order.
pub fn graspable_objects<'s>(input: &SceneInput<'s, '_>) -> Vec<(u16, &'s str)> {
    input
        .scene
        .objects
        .iter()
        .filter(|o| is_graspable(input, &o.type_name))
        .map(|o| (o.instance_id, o.type_name.as_str()))
        .collect()
}

/// An object cloud's points (with its normals when every point has one) and the
/// proposals on it, best first.
#[derive(Clone, Debug)]
pub struct CloudProposals {
    /// The object's points and normals.
    pub cloud: PointCloud,
    /// Proposals, best first.
    pub grasps: Vec<Grasp>,
}

/// The proposals of `cloud` (restricted to its box, the scene cloud for collisions), or why
/// there are none: `no_target_found` without a box, `no_proposal` when the generator gives none.
pub fn cloud_proposals(
    input: &SceneInput<'_, '_>,
    cloud: &ObjectCloud,
    target: u16,
    seed: u64,
) -> Result<CloudProposals, FailureReason> {
    let Some(aabb) = cloud.localisation.aabb else {
        return Err(FailureReason::NoTargetFound);
    };
    let normals = (cloud.normals_world.len() == cloud.points_world.len()
        && !cloud.normals_world.is_empty())
    .then(|| cloud.normals_world.clone());
    let pc = PointCloud {
        points: cloud.points_world.clone(),
        colours: None,
        normals,
    };
    let object_box = Aabb {
        min: aabb.min_world,
        max: aabb.max_world,
    };
    match propose(
        &pc,
        &cloud.scene_points_world,
        &object_box,
        i32::from(target),
        &input.config.proposals,
        seed,
    ) {
        Ok(p) => Ok(CloudProposals {
            cloud: pc,
            grasps: p.grasps,
        }),
        Err(_) => Err(FailureReason::NoProposal),
    }
}

/// `p`'s proposals in the order `ours` tries them: the ones passing the normal filter by
/// score (proposals are best first), then, as the run's `filter.fallback` ranks them, the
/// others (default: by score, i.e. the detector's order); unchanged when the cloud has no
/// normals.
pub fn filter_order(input: &SceneInput<'_, '_>, p: &CloudProposals) -> anyhow::Result<Vec<Grasp>> {
    let (order, _) = filter_order_with(p, &input.config.filter)?;
    Ok(order.into_iter().map(|i| p.grasps[i]).collect())
}

/// The filter's part in one trial: what `f` judged, and whether `executed` (the index of the
/// proposal the robot executed, `None` when none was reachable) passed.
pub fn filter_use(f: &FilterOutcome, executed: Option<usize>) -> metrics::FilterUse {
    metrics::FilterUse {
        proposals: f.verdicts.len() as u32,
        passed: f.verdicts.iter().filter(|v| v.feasible).count() as u32,
        executed_passed: executed.is_some_and(|i| f.verdicts[i].feasible),
    }
}

/// The proposal indices of [`filter_order`] under filter settings `config`, and the filter's
/// output (`None`, and the proposals' own order, when the cloud has no normals).
pub fn filter_order_with(
    p: &CloudProposals,
    config: &FilterConfig,
) -> anyhow::Result<(Vec<usize>, Option<FilterOutcome>)> {
    if p.cloud.normals.is_none() {
        return Ok(((0..p.grasps.len()).collect(), None));
    }
    let f = normal_filter(&p.grasps, &p.cloud.points, &p.cloud, config).context("normal filter")?;
    Ok((f.execution_order(&p.grasps, config.fallback), Some(f)))
}

/// One grasp target's proposals on the field the pick and Fig. 5 use (`ours`' field), as
/// Table II built them for its first trial.
pub struct TargetProposals {
    /// Target instance id.
    pub target: u16,
    /// Its type name.
    pub type_name: String,
    /// The object cloud.
    pub cloud: ObjectCloud,
    /// The proposals, or why there are none.
    pub proposals: Result<CloudProposals, FailureReason>,
    /// The normal filter's output on them, when Table II ran the filter.
    pub filter: Option<FilterOutcome>,
}

/// The serde name of a failure reason (`ik_unreachable`, ...), as trial records give it.
pub fn reason_name(r: FailureReason) -> String {
    serde_json::to_value(r)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| format!("{r:?}"))
}
