<?xml version="1.0"?>
<!--
  mm_ur5e: the mobile manipulator bundled with optcover.

  A skid-steer base carrying a Universal Robots UR5e arm with an RGB-D camera on the flange.

  * Root link `base_link`: frame on the floor (z = 0) at the centre of the base, x forward, z up.
    The base moves as a rigid body, so every joint except the six arm joints is fixed:
    pinocchio.buildModelFromUrdf gives nq == nv == 6 (the arm).
  * Base body: a low 0.8 x 0.56 x 0.2 m box from z = 0.05 to z = 0.25 (its top is the `body_height`
    of mm_ur5e.toml); four wheels of radius 0.125 m just outside its sides. The whole footprint
    (x +-0.4, y +-0.39) lies in a disc of radius 0.56 m about the base centre. A low, compact body
    leaves the arm room to reach down and out under a structure (an earlier 1.0 x 0.7 x 0.38 m body
    made every camera pose below 0.4 m looking up collide with the body).
  * Arm: mounted at the base centre (x = y = 0) on a pedestal (radius 0.08 m) rising from the body
    top to its mounting face at z = 0.3375, so that the shoulder (the intersection of the shoulder pan and
    shoulder lift axes) is at z = 0.3375 + d1 = 0.5 m. The reach sphere therefore has its centre
    on the vertical through the base centre and does not depend on the base yaw.
    Kinematics are UR5e's nominal ones as in Universal Robots' ur_description
    (d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996), with the same joint
    frames; the arm's base frame is turned by pi about z as in ur_description, so at q = 0 the
    arm stretches forward (+x of base_link). Joint limits: +-2 pi, elbow +-pi; velocity pi rad/s.
  * Collision geometry: primitives only (boxes and cylinders) sized like the UR5e links.
  * Camera: a 0.10 x 0.04 x 0.03 m body on the flange (tool0), and `camera_optical_frame` 3.5 cm
    beyond the flange whose z axis is the optical axis, looking out of the flange.
  No mesh files: visual geometry is omitted.
-->
<robot name="mm_ur5e">

  <!-- ===================== mobile base ===================== -->
  <link name="base_link">
    <collision name="base_body">
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.8 0.56 0.2"/></geometry>
    </collision>
    <collision name="arm_pedestal">
      <origin xyz="0 0 0.29375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.0875"/></geometry>
    </collision>
  </link>

  <link name="front_left_wheel_link">
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="front_left_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_left_wheel_link"/>
    <origin xyz="0.26 0.34 0.125" rpy="0 0 0"/>
  </joint>

  <link name="front_right_wheel_link">
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="front_right_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="front_right_wheel_link"/>
    <origin xyz="0.26 -0.34 0.125" rpy="0 0 0"/>
  </joint>

  <link name="rear_left_wheel_link">
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="rear_left_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rear_left_wheel_link"/>
    <origin xyz="-0.26 0.34 0.125" rpy="0 0 0"/>
  </joint>

  <link name="rear_right_wheel_link">
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="rear_right_wheel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="rear_right_wheel_link"/>
    <origin xyz="-0.26 -0.34 0.125" rpy="0 0 0"/>
  </joint>

  <!-- ===================== UR5e arm ===================== -->
  <!-- The arm's pedestal (UR's base_link), its mounting face at z = 0.3375 (shoulder at 0.5). -->
  <link name="arm_base_link">
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/>
    <child link="arm_base_link"/>
    <origin xyz="0 0 0.3375" rpy="0 0 0"/>
  </joint>

  <!-- Frame on the shoulder (pan and lift axes meet there), z = pan axis. Holds the pan motor
       and the lift motor, whose housing reaches out to the upper arm's plane along the lift axis
       (-y of this frame). -->
  <link name="shoulder_link">
    <collision name="pan_housing">
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.09"/></geometry>
    </collision>
    <collision name="lift_housing">
      <origin xyz="0 -0.07 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.076" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="arm_base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <!-- z = lift axis; the arm runs along -x; the tube lies in the plane z = 0.138. -->
  <link name="upper_arm_link">
    <collision name="upper_arm_tube">
      <origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.3"/></geometry>
    </collision>
    <collision name="elbow_housing">
      <origin xyz="-0.425 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.17"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <!-- z = elbow axis; the forearm runs along -x in the plane z = 0.007. -->
  <link name="forearm_link">
    <collision name="forearm_tube">
      <origin xyz="-0.2 0 0.007" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.3"/></geometry>
    </collision>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <!-- z = wrist 1 axis; the housing spans from the forearm's plane to the wrist 2 motor. -->
  <link name="wrist_1_link">
    <collision name="wrist_1_housing">
      <origin xyz="0 0 -0.0425" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.175"/></geometry>
    </collision>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- z = wrist 2 axis. -->
  <link name="wrist_2_link">
    <collision name="wrist_2_housing">
      <origin xyz="0 0 -0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.135"/></geometry>
    </collision>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 -2.044881182297852e-11" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- z = wrist 3 axis, out of the flange; the origin is on the flange face. -->
  <link name="wrist_3_link">
    <collision name="wrist_3_housing">
      <origin xyz="0 0 -0.0425" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.085"/></geometry>
    </collision>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 -2.042830148012698e-11" rpy="1.570796326589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- ROS-Industrial frames as in ur_description: flange (x out of the flange), tool0 (z out). -->
  <link name="flange"/>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <link name="tool0"/>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>

  <!-- ===================== camera ===================== -->
  <!-- RGB-D camera body on the flange (a 5 mm adapter below it), its long side across the flange. -->
  <link name="camera_link">
    <collision name="camera_body">
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.1 0.04 0.03"/></geometry>
    </collision>
  </link>
  <joint name="camera_mount_joint" type="fixed">
    <parent link="tool0"/>
    <child link="camera_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Optical frame: z is the optical axis (out of the flange), x right, y down. -->
  <link name="camera_optical_frame"/>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>

</robot>
