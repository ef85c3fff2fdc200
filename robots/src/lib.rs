//! UR5 (CB3) with a Robotiq 2F-85: descriptions, kinematics and grasp execution in rapier.
