//! Robotiq 2F-85 geometry and actuation limits, in one place.
//!
//! Sources: the 2F-85 instruction manual as quoted in `reference/grasp-sim.md` section 9
//! (stroke 85 mm, grip force 20-235 N, closing speed 20-150 mm/s, 925 g) and the MuJoCo
//! Menagerie pads (two 22 x 8 x 18.75 mm boxes per finger, a 22 x 37.5 mm face). The body and
//! finger boxes are a simplified envelope of the real housing and linkage. These constants
//! must agree with `urdf/ur5_2f85.urdf` (a test checks it); they stay local to `robots` until
//! `grasp::gripper` exposes the shared geometry.
//!
//! Gripper frame (`robotiq_base` in the URDF, the GraspNet grasp frame): x = approach (the
//! flange z axis), y = closing, z = x cross y; origin at the flange face.

/// Largest opening between the pad faces (m): the 85 mm stroke.
pub const STROKE_M: f64 = 0.085;
/// Pad face extent along the approach (m).
pub const PAD_LENGTH_M: f64 = 0.0375;
/// Pad face extent along the gripper z axis, the GraspNet "height" (m).
pub const PAD_WIDTH_M: f64 = 0.022;
/// Pad thickness along the closing direction (m).
pub const PAD_THICKNESS_M: f64 = 0.008;
/// Distance from the flange to the pad start (palm side) along the approach (m).
pub const PAD_START_M: f64 = 0.12;
/// Distance from the flange to the fingertips along the approach (m).
pub const FINGERTIP_M: f64 = PAD_START_M + PAD_LENGTH_M;
/// Distance from the flange to the centre of the pad faces (the URDF `tcp`) (m).
pub const TCP_M: f64 = PAD_START_M + 0.5 * PAD_LENGTH_M;
/// Palm box extent along the approach, from the flange to the palm face (m): the fingers
/// are 60 mm from the palm face to the tip, as `grasp::gripper::GripperGeometry::ROBOTIQ_2F85`.
pub const PALM_DEPTH_M: f64 = FINGERTIP_M - 0.060;
/// Palm box extent along the closing direction (m): 85 mm + two fingers, as `grasp::gripper`.
pub const PALM_WIDTH_M: f64 = 0.101;
/// Palm box extent along the gripper z axis (m): the housing diameter, as `grasp::gripper`.
pub const PALM_HEIGHT_M: f64 = 0.075;
/// Mass of the palm (housing, motor, linkage) (kg).
pub const PALM_MASS_KG: f64 = 0.8;
/// Mass of one finger with its pad (kg); palm + 2 fingers = the 925 g of the datasheet.
pub const FINGER_MASS_KG: f64 = 0.0625;
/// Smallest grip force of the 2F-85 (N).
pub const GRIP_FORCE_MIN_N: f64 = 20.0;
/// Largest grip force of the 2F-85 (N).
pub const GRIP_FORCE_MAX_N: f64 = 235.0;
/// Slowest closing speed, per the datasheet the speed of the opening (m/s).
pub const CLOSING_SPEED_MIN_MPS: f64 = 0.020;
/// Fastest closing speed (m/s).
pub const CLOSING_SPEED_MAX_MPS: f64 = 0.150;
/// Travel of one pad from fully open to closed (m).
pub const PAD_TRAVEL_M: f64 = 0.5 * STROKE_M;

/// The opening (m) the gripper is set to before the approach for a grasp of `width_m`:
/// the grasp width plus `margin_m`, clamped to the stroke.
pub fn pre_grasp_opening_m(width_m: f64, margin_m: f64) -> f64 {
    (width_m + margin_m).clamp(0.0, STROKE_M)
}
