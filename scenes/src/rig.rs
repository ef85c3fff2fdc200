//! The camera rig: 16 scan views, 5 update views and held-out eval views of a tabletop.
//!
//! Every view looks at a target point (default the centre of the object region,
//! (0.45, 0, 0.05) m, the region a UR5 at the origin reaches) from a point on a spherical
//! cap above the table: position = target + distance * (cos(el) cos(az), cos(el) sin(az),
//! sin(el)), azimuth `az` measured from world +x, elevation `el` above the table plane.
//! Views are plausible wrist-camera poses: the distance is shortened (never below
//! [`RigConfig::min_distance_m`]) until the camera is within [`RigConfig::max_reach_m`] of
//! the robot base at the origin, and every camera is above the table.
//!
//! Camera axes follow OpenCV (x right, y down, z forward): z points at the target and the
//! image x axis is horizontal (no roll), so image "up" is world up as far as the tilt allows.
//!
//! Layout (azimuths in degrees; the robot stands at azimuth 180 as seen from the target):
//! - scan: 6 views at elevation 35 over azimuths 110..250, 6 at elevation 55 over 60..300,
//!   4 at elevation 75 over 0, 90, 180, 270;
//! - update: 5 views at elevation 45 over azimuths 135..225;
//! - eval: 2 views at elevation 45 (azimuths 124, 236) and 4 at elevation 65 (84, 132, 228,
//!   276): between the scan rings in elevation and between scan azimuths.
//!
//! Seeded jitter (`rng_for(seed, "rig", &[view])`) perturbs azimuth, elevation and distance.
//! For targets far from the base ([`RigConfig::for_objects`]), views that cannot be placed
//! at the minimum distance within reach are turned in azimuth towards the robot base.
//!
//! These limits are on the camera, not the arm. [`RigConfig::reachable_views`] (what `bench`
//! captures) makes the scan and update views wrist-camera poses the arm really takes: given
//! the arm's IK-and-collision check, a view keeps its nominal pose when the arm reaches it,
//! and otherwise takes the first reachable pose of a nearest-first search around it (closer
//! to the target, then lower or higher, then turned towards the base); each such view carries
//! its joint solution ([`CameraView::wrist_joints_rad`]). On the paper preset (seed 0) 115 of
//! the 160 nominal scan views are reachable; the search places the other 45 (and one of the
//! 50 update views), the camera moving a median 9 cm.

use glam::{Mat4, Vec3, Vec4};
use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraView, Intrinsics, ViewRole};
use crate::rng::rng_for;

/// Errors from building a rig.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A configuration value is out of range.
    #[error("invalid rig config: {field} = {value}: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f32,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A view cannot be placed at least `min_distance_m` from the target, within
    /// `max_reach_m` of the robot base and above `min_height_m`.
    #[error(
        "view {view} cannot be placed {min_distance_m} m from target {target:?} within {max_reach_m} m of the robot base"
    )]
    Unreachable {
        /// The view index.
        view: u32,
        /// The look-at target (m, world).
        target: Vec3,
        /// The reach limit (m).
        max_reach_m: f32,
        /// The minimum distance (m).
        min_distance_m: f32,
    },
    /// No pose the reachability search tried for a view was reachable by the arm.
    #[error(
        "{role:?} view {view}: none of the {tried} wrist-camera poses searched around it is reachable by the arm without collision"
    )]
    NoReachablePose {
        /// The view index.
        view: u32,
        /// Its role.
        role: ViewRole,
        /// Poses tried.
        tried: usize,
    },
    /// The eye and target coincide or the view direction is vertical, so no pose exists.
    #[error("degenerate look-at: eye {eye:?}, target {target:?}")]
    DegenerateLookAt {
        /// Camera centre (m, world).
        eye: Vec3,
        /// Look-at target (m, world).
        target: Vec3,
    },
}

/// Where and how the rig places its cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RigConfig {
    /// Point every camera looks at, world frame (m) (default: (0.45, 0, 0.05), the object region centre).
    pub target_world: Vec3,
    /// Nearest camera distance to the target (m) (default: 0.40).
    pub min_distance_m: f32,
    /// Farthest camera distance to the target (m) (default: 0.70; distances cycle between min and max).
    pub max_distance_m: f32,
    /// Largest allowed distance of a camera from the robot base at the origin (m) (default: 0.85, UR5 reach).
    pub max_reach_m: f32,
    /// Lowest allowed camera height above the table top z = 0 (m) (default: 0.15).
    pub min_height_m: f32,
    /// Uniform azimuth jitter half-width (degrees) (default: 4.0; 0 = no jitter).
    pub azimuth_jitter_deg: f32,
    /// Uniform elevation jitter half-width (degrees) (default: 2.0).
    pub elevation_jitter_deg: f32,
    /// Uniform distance jitter half-width (m) (default: 0.02).
    pub distance_jitter_m: f32,
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            target_world: Vec3::new(0.45, 0.0, 0.05),
            min_distance_m: 0.40,
            max_distance_m: 0.70,
            max_reach_m: 0.85,
            min_height_m: 0.15,
            azimuth_jitter_deg: 4.0,
            elevation_jitter_deg: 2.0,
            distance_jitter_m: 0.02,
        }
    }
}

/// Number of scan views (the paper's 16 viewpoints).
pub const SCAN_VIEWS: usize = 16;
/// Number of update views captured after a pick-and-place.
pub const UPDATE_VIEWS: usize = 5;
/// Number of held-out evaluation views.
pub const EVAL_VIEWS: usize = 6;

/// How much closer to the target (m) each distance step of the reachability search puts
/// the camera ([`RigConfig::reachable_views`]); index = steps.
pub const SEARCH_DISTANCE_STEPS_M: [f32; 5] = [0.0, 0.05, 0.10, 0.15, 0.20];
/// Elevation offsets (degrees) of the reachability search: 0, then one step down and up,
/// then two.
pub const SEARCH_ELEVATION_STEPS_DEG: [f32; 5] = [0.0, -10.0, 10.0, -20.0, 20.0];
/// Azimuth turns (degrees) towards the robot base of the reachability search (never past the
/// base direction); index = steps.
pub const SEARCH_AZIMUTH_STEPS_DEG: [f32; 4] = [0.0, 15.0, 30.0, 45.0];
/// Nearest camera distance to the target (m) a searched pose may have (the sensor's depth
/// range starts at 0.2 m, and closer views see too little of the table).
pub const SEARCH_MIN_DISTANCE_M: f32 = 0.30;
/// Elevations (degrees, inclusive) a searched pose may have (above 85 the look-at is close
/// to vertical; below 15 the view grazes the table).
pub const SEARCH_ELEVATION_RANGE_DEG: (f32, f32) = (15.0, 85.0);

/// A camera position on the sphere around the rig target.
#[derive(Clone, Copy, Debug)]
struct SpherePose {
    azimuth_rad: f32,
    elevation_rad: f32,
    distance_m: f32,
    /// Unit direction from the target to the camera.
    dir: Vec3,
}

/// Nominal (azimuth deg, elevation deg) of every view, by role, before jitter.
fn nominal_layout() -> Vec<(ViewRole, f32, f32)> {
    let mut out = Vec::with_capacity(SCAN_VIEWS + UPDATE_VIEWS + EVAL_VIEWS);
    let spread = |n: usize, from: f32, to: f32| -> Vec<f32> {
        (0..n)
            .map(|i| from + (to - from) * i as f32 / (n - 1) as f32)
            .collect()
    };
    for az in spread(6, 110.0, 250.0) {
        out.push((ViewRole::Scan, az, 35.0));
    }
    for az in spread(6, 60.0, 300.0) {
        out.push((ViewRole::Scan, az, 55.0));
    }
    for az in [0.0, 90.0, 180.0, 270.0] {
        out.push((ViewRole::Scan, az, 75.0));
    }
    for az in spread(5, 135.0, 225.0) {
        out.push((ViewRole::Update, az, 45.0));
    }
    // Eval: between the scan rings in elevation and between scan azimuths.
    for az in [124.0, 236.0] {
        out.push((ViewRole::Eval, az, 45.0));
    }
    for az in [84.0, 132.0, 228.0, 276.0] {
        out.push((ViewRole::Eval, az, 65.0));
    }
    out
}

impl RigConfig {
    fn validate(&self) -> Result<(), RigError> {
        let bad = |field, value, reason| {
            Err(RigError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        if !self.target_world.is_finite() {
            return bad("target_world", f32::NAN, "must be finite");
        }
        if self.min_distance_m.is_nan() || self.min_distance_m <= 0.05 {
            return bad("min_distance_m", self.min_distance_m, "must be > 0.05 m");
        }
        if !self.max_distance_m.is_finite() || self.max_distance_m < self.min_distance_m {
            return bad(
                "max_distance_m",
                self.max_distance_m,
                "must be >= min_distance_m",
            );
        }
        if self.max_reach_m.is_nan() || self.max_reach_m <= 0.0 {
            return bad("max_reach_m", self.max_reach_m, "must be > 0");
        }
        for (field, value) in [
            ("azimuth_jitter_deg", self.azimuth_jitter_deg),
            ("elevation_jitter_deg", self.elevation_jitter_deg),
            ("distance_jitter_m", self.distance_jitter_m),
            ("min_height_m", self.min_height_m),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return bad(field, value, "must be finite and >= 0");
            }
        }
        Ok(())
    }

    /// All views of the rig (scan, then update, then eval), indexed 0.. in that order, at
    /// their nominal (jittered) poses, placed without the arm (`wrist_joints_rad` is `None`).
    ///
    /// Deterministic in `seed`. Fails on an invalid config, or if the reach and height
    /// limits cannot both be met at the minimum distance.
    pub fn views(&self, intrinsics: Intrinsics, seed: u64) -> Result<Vec<CameraView>, RigError> {
        self.validate()?;
        nominal_layout()
            .into_iter()
            .enumerate()
            .map(|(i, (role, az_deg, el_deg))| {
                let pose = self.nominal_pose(i, az_deg, el_deg, seed)?;
                self.view_at(i, role, intrinsics, pose)
            })
            .collect()
    }

    /// The views of [`RigConfig::views`], with every view the arm takes (scan and update)
    /// posed where the arm can put its wrist camera: `wrist_joints` returns the joint angles
    /// (rad) that place the camera at a pose without collision, or `None`. A view keeps its
    /// nominal pose when the arm reaches it; otherwise the first reachable pose of a
    /// nearest-first search around it is taken ([`SEARCH_DISTANCE_STEPS_M`],
    /// [`SEARCH_ELEVATION_STEPS_DEG`], [`SEARCH_AZIMUTH_STEPS_DEG`]: the camera moved closer
    /// to the target, then up or down in elevation, then turned towards the robot base, in
    /// order of the number of steps, still looking at the target). Eval views are held-out
    /// measurement cameras, not wrist poses: they keep their nominal pose and no joints.
    ///
    /// Fails with [`RigError::NoReachablePose`] when no searched pose of some view is reachable.
    pub fn reachable_views(
        &self,
        intrinsics: Intrinsics,
        seed: u64,
        wrist_joints: &(dyn Fn(&CameraView) -> Option<[f64; 6]> + Sync),
    ) -> Result<Vec<CameraView>, RigError> {
        self.validate()?;
        let layout = nominal_layout();
        let mut views = Vec::with_capacity(layout.len());
        for (i, (role, az_deg, el_deg)) in layout.into_iter().enumerate() {
            let nominal = self.nominal_pose(i, az_deg, el_deg, seed)?;
            if role == ViewRole::Eval {
                views.push(self.view_at(i, role, intrinsics, nominal)?);
                continue;
            }
            let poses = self.search_poses(nominal);
            let tried = poses.len();
            let mut placed = None;
            for pose in poses {
                let Ok(mut view) = self.view_at(i, role, intrinsics, pose) else {
                    continue;
                };
                if let Some(q) = wrist_joints(&view) {
                    view.wrist_joints_rad = Some(q);
                    placed = Some(view);
                    break;
                }
            }
            views.push(placed.ok_or(RigError::NoReachablePose {
                view: i as u32,
                role,
                tried,
            })?);
        }
        Ok(views)
    }

    /// The jittered nominal pose of view `i`, checked against the reach and height limits.
    fn nominal_pose(
        &self,
        i: usize,
        az_deg: f32,
        el_deg: f32,
        seed: u64,
    ) -> Result<SpherePose, RigError> {
        let mut rng = rng_for(seed, "rig", &[i as u64]);
        let mut jitter = |half: f32| {
            if half > 0.0 {
                rng.random_range(-half..=half)
            } else {
                0.0
            }
        };
        let az = (az_deg + jitter(self.azimuth_jitter_deg)).to_radians();
        let el = (el_deg + jitter(self.elevation_jitter_deg)).to_radians();
        // Distances cycle through [min, max] with a 5-step pattern so rings mix near and far views.
        let t = (i % 5) as f32 / 4.0;
        let nominal = self.min_distance_m + t * (self.max_distance_m - self.min_distance_m);
        let jittered = nominal + jitter(self.distance_jitter_m);
        let dir = self.reachable_direction(az, el);
        let distance = jittered
            .clamp(self.min_distance_m, self.max_distance_m)
            .min(self.max_distance_within_reach(dir));
        let eye = self.target_world + distance * dir;
        if eye.length() > self.max_reach_m + 1e-4
            || eye.z < self.min_height_m
            || distance < self.min_distance_m - 1e-4
        {
            return Err(RigError::Unreachable {
                view: i as u32,
                target: self.target_world,
                max_reach_m: self.max_reach_m,
                min_distance_m: self.min_distance_m,
            });
        }
        Ok(SpherePose {
            azimuth_rad: dir.y.atan2(dir.x),
            elevation_rad: dir.z.clamp(-1.0, 1.0).asin(),
            distance_m: distance,
            dir,
        })
    }

    /// The camera of view `i` at `pose` (looking at the target, no joints).
    fn view_at(
        &self,
        i: usize,
        role: ViewRole,
        intrinsics: Intrinsics,
        pose: SpherePose,
    ) -> Result<CameraView, RigError> {
        let eye = self.target_world + pose.distance_m * pose.dir;
        Ok(CameraView {
            index: i as u32,
            role,
            intrinsics,
            world_from_camera: look_at(eye, self.target_world)?,
            wrist_joints_rad: None,
        })
    }

    /// The poses [`RigConfig::reachable_views`] tries for a view, nearest first: the nominal
    /// pose, then every combination of one distance, elevation and azimuth step (each list's
    /// index is its number of steps) in order of the total number of steps, ties in the order
    /// distance, elevation, azimuth; poses closer than [`SEARCH_MIN_DISTANCE_M`], below
    /// `min_height_m` or outside elevations [`SEARCH_ELEVATION_RANGE_DEG`] are left out.
    fn search_poses(&self, nominal: SpherePose) -> Vec<SpherePose> {
        let target = self.target_world;
        let towards_base = (-target.y).atan2(-target.x);
        let mut turn = towards_base - nominal.azimuth_rad;
        turn =
            (turn + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        let mut combos = Vec::new();
        for (di, dd) in SEARCH_DISTANCE_STEPS_M.iter().enumerate() {
            for (ei, de) in SEARCH_ELEVATION_STEPS_DEG.iter().enumerate() {
                for (ai, da) in SEARCH_AZIMUTH_STEPS_DEG.iter().enumerate() {
                    // Elevation steps alternate down/up: entries 1, 2 are one step, 3, 4 two.
                    let steps = di + ei.div_ceil(2) + ai;
                    combos.push((steps, di, ei, ai, *dd, *de, *da));
                }
            }
        }
        combos.sort_by_key(|c| (c.0, c.1, c.2, c.3));
        let (lo, hi) = SEARCH_ELEVATION_RANGE_DEG;
        combos
            .into_iter()
            .filter_map(|(steps, _, _, _, dd, de, da)| {
                if steps == 0 {
                    return Some(nominal);
                }
                let distance_m = nominal.distance_m - dd;
                let el_deg = nominal.elevation_rad.to_degrees() + de;
                if distance_m < SEARCH_MIN_DISTANCE_M || !(lo..=hi).contains(&el_deg) {
                    return None;
                }
                // Turn towards the base, never past it.
                let step = da.to_radians().min(turn.abs()) * turn.signum();
                let az = nominal.azimuth_rad + step;
                let el = el_deg.to_radians();
                let dir = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let eye = target + distance_m * dir;
                (eye.z >= self.min_height_m).then_some(SpherePose {
                    azimuth_rad: az,
                    elevation_rad: el,
                    distance_m,
                    dir,
                })
            })
            .collect()
    }

    /// The unit direction from the target at azimuth `az` and elevation `el` (rad), turned
    /// towards the robot base in steps of a tenth of the angle between them until a camera
    /// `min_distance_m` away is within `max_reach_m` (far targets would otherwise put the
    /// far-side views out of reach). Unchanged when it is already reachable.
    fn reachable_direction(&self, az: f32, el: f32) -> Vec3 {
        let at = |a: f32| Vec3::new(el.cos() * a.cos(), el.cos() * a.sin(), el.sin());
        let t = self.target_world;
        let towards_base = (-t.y).atan2(-t.x);
        let mut delta = towards_base - az;
        delta =
            (delta + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        for step in 0..=10 {
            let dir = at(az + delta * step as f32 / 10.0);
            if self.max_distance_within_reach(dir) >= self.min_distance_m {
                return dir;
            }
        }
        at(towards_base)
    }

    /// Largest distance d along unit `dir` from the target with |target + d dir| <= max_reach_m.
    fn max_distance_within_reach(&self, dir: Vec3) -> f32 {
        // |t + d u|^2 = r^2  ->  d^2 + 2 (t.u) d + |t|^2 - r^2 = 0, positive root.
        let t = self.target_world;
        let b = t.dot(dir);
        let c = t.length_squared() - self.max_reach_m * self.max_reach_m;
        let disc = b * b - c;
        if disc < 0.0 {
            return 0.0;
        }
        (-b + disc.sqrt()).max(0.0)
    }
}

impl RigConfig {
    /// The default rig aimed at a set of object positions (world, m), e.g. the origins of
    /// a scene's `world_from_object`: the target is the centre of their horizontal bounds
    /// at the default target height, and the distance range grows with their spread so that
    /// the objects fit in the vertical field of view `fov_y_rad` as far as the limits allow:
    /// `max_distance_m = clamp(r / tan(0.45 fov_y), 0.55, 0.80)` and `min_distance_m =
    /// clamp(0.7 max_distance_m, 0.40, 0.60)`, with `r` the largest horizontal distance of a
    /// position from the target plus 5 cm. The reach limit still shortens far views. With no
    /// positions this is the default rig.
    pub fn for_objects(positions_world: &[Vec3], fov_y_rad: f32) -> Self {
        let base = Self::default();
        let Some(first) = positions_world.first() else {
            return base;
        };
        let (lo, hi) = positions_world
            .iter()
            .fold((*first, *first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        let centre = (lo + hi) / 2.0;
        let target_world = Vec3::new(centre.x, centre.y, base.target_world.z);
        let r = positions_world
            .iter()
            .map(|p| (p.truncate() - target_world.truncate()).length())
            .fold(0.0f32, f32::max)
            + 0.05;
        let half = (0.45 * fov_y_rad).clamp(0.05, 1.4);
        let max_distance_m = (r / half.tan()).clamp(0.55, 0.80);
        let min_distance_m = (0.7 * max_distance_m).clamp(0.40, 0.60);
        Self {
            target_world,
            min_distance_m,
            max_distance_m,
            ..base
        }
    }
}

/// The vertical field of view (rad) of pinhole intrinsics.
pub fn fov_y_rad(intrinsics: &Intrinsics) -> f32 {
    2.0 * (intrinsics.height as f32 / (2.0 * intrinsics.fy)).atan()
}

/// The standard rig (default [`RigConfig`]) at the given intrinsics.
pub fn standard_views(intrinsics: Intrinsics, seed: u64) -> Result<Vec<CameraView>, RigError> {
    RigConfig::default().views(intrinsics, seed)
}

/// Camera-to-world pose of a camera at `eye` looking at `target` (OpenCV axes, no roll:
/// the camera x axis is horizontal and the camera y axis points down-ish in the world).
pub fn look_at(eye: Vec3, target: Vec3) -> Result<Mat4, RigError> {
    let degenerate = || RigError::DegenerateLookAt { eye, target };
    let z = (target - eye).try_normalize().ok_or_else(degenerate)?;
    let x = z.cross(Vec3::Z).try_normalize().ok_or_else(degenerate)?;
    let y = z.cross(x);
    Ok(Mat4::from_cols(
        x.extend(0.0),
        y.extend(0.0),
        z.extend(0.0),
        Vec4::new(eye.x, eye.y, eye.z, 1.0),
    ))
}
