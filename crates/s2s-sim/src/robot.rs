//! The robot every task uses (`assets/robot/arm.xml`): its sizes and names.

/// Arm joints (the Panda's seven).
pub const ARM_JOINTS: usize = 7;
/// State and action: 7 joint angles (rad) and the gripper opening (m).
pub const STATE_DIM: usize = ARM_JOINTS + 1;
pub const ACTION_DIM: usize = ARM_JOINTS + 1;
/// Fingertip separation with the gripper fully open.
pub const GRIPPER_MAX_OPENING_M: f64 = 0.08;
/// Camera names, in the order of every observation's images.
pub const CAMERAS: [&str; 2] = ["front", "wrist"];
/// The robot's name in datasets.
pub const ROBOT_TYPE: &str = "s2s_panda_primitive";
