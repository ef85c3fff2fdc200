<?xml version="1.0"?>
<!--
  UR5 (CB3) with a Robotiq 2F-85 on the flange and a RealSense D455 wrist-camera mount, for ggbench.

  Written for ggbench from the published UR5 standard-DH parameters (ros-industrial/universal_robot,
  ur_description/config/ur5/physical_parameters.yaml): d1 = 0.089159, a2 = -0.425, a3 = -0.39225,
  d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m, alpha = [pi/2, 0, 0, pi/2, -pi/2, 0].
  Every link frame below is the DH frame of the previous joint turned by its joint angle, so the joint
  origins are the constant DH factors Tz(d_i) Tx(a_i) Rx(alpha_i) and every axis is z.
  base_link is the DH frame 0 (world = robot base frame, z up); unlike ur_description there is no
  diag(-1, -1, 1) base_link -> base rotation, so the DH kinematics hold in the world frame directly.

  Limits (CB3 manual): +-360 deg on every joint except the elbow (+-180 deg, the ur_description
  convention), 180 deg/s on every joint, 150 N m (base, shoulder, elbow) and 28 N m (wrists).
  Masses: physical_parameters.yaml. Collision geometry: cylinders of the real link radii and lengths.

  Gripper (Robotiq 2F-85, simplified): frame robotiq_base has x = approach (flange z), y = closing,
  z = x cross y (the GraspNet grasp frame). The two pads are prismatic joints along y (q = inward
  travel from fully open, 0 .. 0.0425 m; 85 mm stroke); the real linkage's mimic joints are replaced by
  this coupled pair. tcp is the centre between the pad faces. Dimensions as robots::gripper.

  camera_color_optical_frame: the paper's camera2hand, 45 deg about the flange z and
  (0.008, -0.008, 0.026) m, OpenCV axes (z = viewing direction = flange z).
-->
<robot name="ur5_2f85">
  <link name="base_link">
    <inertial>
      <mass value="4.0"/>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/>
    </inertial>
    <collision name="base">
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.06"/></geometry>
    </collision>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <mass value="3.7"/>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <inertia ixx="0.0103" ixy="0" ixz="0" iyy="0.0103" iyz="0" izz="0.00666"/>
    </inertial>
    <collision name="shoulder">
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.06"/></geometry>
    </collision>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <link name="upper_arm_link">
    <inertial>
      <mass value="8.393"/>
      <origin xyz="-0.2125 0 0.13585" rpy="0 0 0"/>
      <inertia ixx="0.0151" ixy="0" ixz="0" iyy="0.1339" iyz="0" izz="0.1339"/>
    </inertial>
    <collision name="shoulder_housing">
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.14"/></geometry>
    </collision>
    <collision name="upper_arm_tube">
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.305"/></geometry>
    </collision>
    <collision name="elbow_housing">
      <origin xyz="-0.425 0 0.076" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.13"/></geometry>
    </collision>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <link name="forearm_link">
    <inertial>
      <mass value="2.275"/>
      <origin xyz="-0.196125 0 0.01615" rpy="0 0 0"/>
      <inertia ixx="0.0041" ixy="0" ixz="0" iyy="0.0312" iyz="0" izz="0.0312"/>
    </inertial>
    <collision name="forearm_tube">
      <origin xyz="-0.2 0 0.01615" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.30"/></geometry>
    </collision>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <link name="wrist_1_link">
    <inertial>
      <mass value="1.219"/>
      <origin xyz="0 0 0.09" rpy="0 0 0"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0012"/>
    </inertial>
    <collision name="wrist_1">
      <origin xyz="0 0 0.065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <link name="wrist_2_link">
    <inertial>
      <mass value="1.219"/>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0012"/>
    </inertial>
    <collision name="wrist_2">
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
    </collision>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <link name="wrist_3_link">
    <inertial>
      <mass value="0.1879"/>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <collision name="wrist_3">
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.05"/></geometry>
    </collision>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>

  <link name="tool0"/>

  <joint name="gripper_mount_joint" type="fixed">
    <parent link="tool0"/>
    <child link="robotiq_base"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 0"/>
  </joint>

  <link name="robotiq_base">
    <inertial>
      <mass value="0.8"/>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <inertia ixx="0.0011" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0015"/>
    </inertial>
    <collision name="palm">
      <origin xyz="0.04875 0 0" rpy="0 0 0"/>
      <geometry><box size="0.0975 0.101 0.075"/></geometry>
    </collision>
  </link>

  <joint name="left_pad_joint" type="prismatic">
    <parent link="robotiq_base"/>
    <child link="left_pad"/>
    <origin xyz="0 0.0465 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.0425" effort="235.0" velocity="0.075"/>
  </joint>

  <link name="left_pad">
    <inertial>
      <mass value="0.0625"/>
      <origin xyz="0.13 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <collision name="left_finger">
      <origin xyz="0.10875 0.004 0" rpy="0 0 0"/>
      <geometry><box size="0.0225 0.012 0.022"/></geometry>
    </collision>
    <collision name="left_pad_face">
      <origin xyz="0.13875 0 0" rpy="0 0 0"/>
      <geometry><box size="0.0375 0.008 0.022"/></geometry>
    </collision>
  </link>

  <joint name="right_pad_joint" type="prismatic">
    <parent link="robotiq_base"/>
    <child link="right_pad"/>
    <origin xyz="0 -0.0465 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.0425" effort="235.0" velocity="0.075"/>
    <mimic joint="left_pad_joint" multiplier="1.0" offset="0.0"/>
  </joint>

  <link name="right_pad">
    <inertial>
      <mass value="0.0625"/>
      <origin xyz="0.13 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <collision name="right_finger">
      <origin xyz="0.10875 -0.004 0" rpy="0 0 0"/>
      <geometry><box size="0.0225 0.012 0.022"/></geometry>
    </collision>
    <collision name="right_pad_face">
      <origin xyz="0.13875 0 0" rpy="0 0 0"/>
      <geometry><box size="0.0375 0.008 0.022"/></geometry>
    </collision>
  </link>

  <joint name="tcp_joint" type="fixed">
    <parent link="robotiq_base"/>
    <child link="tcp"/>
    <origin xyz="0.13875 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tcp"/>

  <joint name="camera_mount_joint" type="fixed">
    <parent link="tool0"/>
    <child link="camera_color_optical_frame"/>
    <origin xyz="0.008 -0.008 0.026" rpy="0 0 0.7853981633974483"/>
  </joint>

  <link name="camera_color_optical_frame"/>
</robot>
