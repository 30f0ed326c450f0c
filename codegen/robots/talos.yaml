# Talos (PAL Robotics), reduced to its sagittal model about the left sole by
# `zmpguard import`. Source: talos_reduced.urdf of the pip package
# example-robot-data 6.0.0 (robots/talos_data, upstream
# https://github.com/pal-robotics/talos_robot, license Apache-2.0, which permits
# redistributing derived data with this notice; the derivation is the reduction
# below: 9 pitch joints kept, the other joints locked at 0, fixed frames merged,
# lateral offsets projected out). Regenerate with:
#
#   zmpguard import talos_reduced.urdf --stance-link left_sole_link \
#     --support -0.107 0.096 --ground-z 0 --keep leg_left_5_joint,leg_left_4_joint,leg_left_3_joint,torso_2_joint,arm_left_4_joint,arm_right_4_joint,leg_right_3_joint,leg_right_4_joint,leg_right_5_joint \
#     -o talos.yaml
#
# The support [-0.107, 0.096] m is the flat bottom of the foot's collision mesh
# (meshes/v2/ankle_X_collision.stl) along the sole's x; without --support and
# --ground-z the import reads that mesh itself and finds [-0.1077, 0.0965] m,
# its lowest vertex 0.4 mm below the sole frame (the sole plane kept here).
# q = the URDF joint values (signs and zeros as in the URDF); velocity_limit (rad/s) and
# effort_limit (N m) are the URDF's <limit>; the provenance block records the
# rest. Masses kg, lengths m, inertias kg m^2 (about y at the CoM).
name: talos
description: sagittal model of talos_reduced.urdf about left_sole_link (zmpguard import)
gravity: 9.81
support:
- -0.107
- 0.096
links:
- name: left_sole_link
  mass: 2.8488999999999995
  com:
  - -0.016511975042999054
  - 0.09573377022710519
  inertia: 0.025331962190188018
  points:
    heel:
    - -0.107
    - 0.0
    toe:
    - 0.096
    - 0.0
    leg_left_5_link:
    - 0.0
    - 0.10699999999999998
    leg_left_6_link:
    - 0.0
    - 0.10699999999999998
    left_sole_link:
    - 0.0
    - 0.0
- name: leg_left_4_link
  parent: left_sole_link
  joint:
    name: leg_left_5_joint
    origin:
    - 0.0
    - 0.10699999999999998
    pitch: 0.0
    axis: -y
    limits:
    - -1.309
    - 0.768
    K: 100.0
    velocity_limit: 5.8
    effort_limit: 160.0
  mass: 3.63668
  com:
  - 0.0152
  - 0.20437000000000005
  inertia: 0.029336
  points:
    leg_left_4_link:
    - 0.0
    - 0.32500000000000007
- name: leg_left_3_link
  parent: leg_left_4_link
  joint:
    name: leg_left_4_joint
    origin:
    - 0.0
    - 0.32500000000000007
    pitch: 0.0
    axis: -y
    limits:
    - 0.0
    - 2.618
    K: 100.0
    velocity_limit: 7.0
    effort_limit: 300.0
  mass: 6.82734
  com:
  - 0.00658
  - 0.20722000000000007
  inertia: 0.108447
  points:
    leg_left_3_link:
    - 0.0
    - 0.38
- name: leg_left_2_link
  parent: leg_left_3_link
  joint:
    name: leg_left_3_joint
    origin:
    - 0.0
    - 0.38
    pitch: 0.0
    axis: -y
    limits:
    - -2.095
    - 0.7
    K: 100.0
    velocity_limit: 5.8
    effort_limit: 160.0
  mass: 25.085949999999997
  com:
  - -0.024664739700908277
  - 0.15551196703732584
  inertia: 0.3714849929315314
  points:
    torso_1_link:
    - 0.02
    - 0.34325000000000006
    base_link:
    - 0.02
    - 0.27105
    leg_left_1_link:
    - 0.0
    - 0.0
    leg_left_2_link:
    - 0.0
    - 0.0
    leg_right_1_link:
    - 0.0
    - 0.0
    leg_right_2_link:
    - 0.0
    - 0.0
- name: torso_2_link
  parent: leg_left_2_link
  joint:
    name: torso_2_joint
    origin:
    - 0.02
    - 0.34325000000000006
    pitch: 0.0
    axis: y
    limits:
    - -0.261799387799
    - 0.785398163397
    K: 100.0
    velocity_limit: 5.4
    effort_limit: 78.0
  mass: 28.7966
  com:
  - -0.024512963575561004
  - 0.19000552451331054
  inertia: 0.5141215566579632
  points:
    torso_2_link:
    - 0.0
    - 0.0
    imu_link:
    - 0.04925
    - 0.07799999999999985
    head_1_link:
    - 0.0
    - 0.31599999999999984
    head_2_link:
    - 0.0
    - 0.31599999999999984
    rgbd_link:
    - 0.066
    - 0.5142
    rgbd_optical_frame:
    - 0.066
    - 0.5142
    arm_left_1_link:
    - 0.0
    - 0.23199999999999998
    arm_left_2_link:
    - 0.00493
    - 0.2787299999999999
    arm_left_3_link:
    - 0.00493
    - 0.2787299999999999
    arm_right_1_link:
    - 0.0
    - 0.23199999999999998
    arm_right_2_link:
    - 0.00493
    - 0.2787299999999999
    arm_right_3_link:
    - 0.00493
    - 0.2787299999999999
- name: arm_left_4_link
  parent: torso_2_link
  joint:
    name: arm_left_4_joint
    origin:
    - 0.024929999999999997
    - 0.005730000000000013
    pitch: 0.0
    axis: y
    limits:
    - -2.35619449019
    - 0.0
    K: 100.0
    velocity_limit: 4.58
    effort_limit: 17.86
  mass: 4.881901000000001
  com:
  - -0.015627596539749572
  - -0.21796789571931108
  inertia: 0.09598954886543949
  points:
    arm_left_4_link:
    - 0.0
    - 0.0
    arm_left_5_link:
    - -0.019999999999999997
    - -0.2643
    arm_left_6_link:
    - -0.019999999999999997
    - -0.2643
    arm_left_7_link:
    - -0.019999999999999997
    - -0.2643
    wrist_left_ft_link:
    - -0.019999999999999997
    - -0.3153
    wrist_left_ft_tool_link:
    - -0.019999999999999997
    - -0.328025
    gripper_left_base_link:
    - -0.019999999999999997
    - -0.35677500000000006
    gripper_left_motor_double_link:
    - -0.019999999999999997
    - -0.386775
    gripper_left_inner_double_link:
    - -0.019999999999999997
    - -0.412755
    gripper_left_fingertip_1_link:
    - 0.01200000000000001
    - -0.47828499999999996
    gripper_left_fingertip_2_link:
    - -0.052
    - -0.47828499999999996
    gripper_left_motor_single_link:
    - -0.019999999999999997
    - -0.386775
    gripper_left_inner_single_link:
    - -0.019999999999999997
    - -0.412755
    gripper_left_fingertip_3_link:
    - -0.019999999999999997
    - -0.47828499999999996
- name: arm_right_4_link
  parent: torso_2_link
  joint:
    name: arm_right_4_joint
    origin:
    - 0.024929999999999997
    - 0.005730000000000013
    pitch: 0.0
    axis: y
    limits:
    - -2.35619449019
    - 0.0
    K: 100.0
    velocity_limit: 4.58
    effort_limit: 17.86
  mass: 4.881901000000001
  com:
  - -0.017389639358709495
  - -0.21796789571931108
  inertia: 0.0960496154303951
  points:
    arm_right_4_link:
    - 0.0
    - 0.0
    arm_right_5_link:
    - -0.019999999999999997
    - -0.2643
    arm_right_6_link:
    - -0.019999999999999997
    - -0.2643
    arm_right_7_link:
    - -0.019999999999999997
    - -0.2643
    wrist_right_ft_link:
    - -0.019999999999999997
    - -0.3153
    wrist_right_ft_tool_link:
    - -0.019999999999999997
    - -0.328025
    gripper_right_base_link:
    - -0.019999999999999997
    - -0.35677500000000006
    gripper_right_motor_double_link:
    - -0.019999999999801683
    - -0.386775
    gripper_right_inner_double_link:
    - -0.019999999999948583
    - -0.412755
    gripper_right_fingertip_1_link:
    - -0.05199999999949917
    - -0.47828499999999996
    gripper_right_fingertip_2_link:
    - 0.012000000000500832
    - -0.47828499999999996
    gripper_right_motor_single_link:
    - -0.02000000000019831
    - -0.386775
    gripper_right_inner_single_link:
    - -0.02000000000005141
    - -0.412755
    gripper_right_fingertip_3_link:
    - -0.02000000000050082
    - -0.47828499999999996
- name: leg_right_3_link
  parent: leg_left_2_link
  joint:
    name: leg_right_3_joint
    origin:
    - 0.0
    - 0.0
    pitch: 0.0
    axis: y
    limits:
    - -2.095
    - 0.7
    K: 100.0
    velocity_limit: 5.8
    effort_limit: 160.0
  mass: 6.82734
  com:
  - 0.00658
  - -0.17277999999999993
  inertia: 0.108447
  points:
    leg_right_3_link:
    - 0.0
    - 0.0
- name: leg_right_4_link
  parent: leg_right_3_link
  joint:
    name: leg_right_4_joint
    origin:
    - 0.0
    - -0.38
    pitch: 0.0
    axis: y
    limits:
    - 0.0
    - 2.618
    K: 100.0
    velocity_limit: 7.0
    effort_limit: 300.0
  mass: 3.63668
  com:
  - 0.0152
  - -0.12063000000000001
  inertia: 0.029336
  points:
    leg_right_4_link:
    - 0.0
    - 0.0
- name: leg_right_5_link
  parent: leg_right_4_link
  joint:
    name: leg_right_5_joint
    origin:
    - 0.0
    - -0.32500000000000007
    pitch: 0.0
    axis: y
    limits:
    - -1.309
    - 0.768
    K: 100.0
    velocity_limit: 5.8
    effort_limit: 160.0
  mass: 2.8488999999999995
  com:
  - -0.016511975042999054
  - -0.011266229772894792
  inertia: 0.025331962190188018
  points:
    leg_right_5_link:
    - 0.0
    - 0.0
    leg_right_6_link:
    - 0.0
    - 0.0
    right_sole_link:
    - 0.0
    - -0.10699999999999998
provenance:
  source: talos_reduced.urdf
  sha256: dd03ab48128523f7ffd93452ff9361e01dfd23c099540010e1ca200595bf13e9
  stance_link: left_sole_link
  ground_z: 0.0
  sole_from: --ground-z
  axis_tolerance: 1.0e-05
  kept:
  - leg_left_5_joint
  - leg_left_4_joint
  - leg_left_3_joint
  - torso_2_joint
  - arm_left_4_joint
  - arm_right_4_joint
  - leg_right_3_joint
  - leg_right_4_joint
  - leg_right_5_joint
  locked:
    torso_1_joint: 0.0
    head_1_joint: 0.0
    head_2_joint: 0.0
    arm_left_1_joint: 0.0
    arm_left_2_joint: 0.0
    arm_left_3_joint: 0.0
    arm_left_5_joint: 0.0
    arm_left_6_joint: 0.0
    arm_left_7_joint: 0.0
    arm_right_1_joint: 0.0
    arm_right_2_joint: 0.0
    arm_right_3_joint: 0.0
    arm_right_5_joint: 0.0
    arm_right_6_joint: 0.0
    arm_right_7_joint: 0.0
    gripper_left_joint: 0.0
    gripper_right_joint: 0.0
    leg_left_1_joint: 0.0
    leg_left_2_joint: 0.0
    leg_left_6_joint: 0.0
    leg_right_1_joint: 0.0
    leg_right_2_joint: 0.0
    leg_right_6_joint: 0.0
  fixed_merged:
  - gripper_left_base_link_joint
  - gripper_left_fingertip_1_joint
  - gripper_left_fingertip_2_joint
  - gripper_left_fingertip_3_joint
  - gripper_left_inner_double_joint
  - gripper_left_inner_single_joint
  - gripper_left_motor_single_joint
  - gripper_right_base_link_joint
  - gripper_right_fingertip_1_joint
  - gripper_right_fingertip_2_joint
  - gripper_right_fingertip_3_joint
  - gripper_right_inner_double_joint
  - gripper_right_inner_single_joint
  - gripper_right_motor_single_joint
  - imu_joint
  - leg_left_sole_fix_joint
  - leg_right_sole_fix_joint
  - rgbd_depth_joint
  - rgbd_depth_optical_joint
  - rgbd_joint
  - rgbd_optical_joint
  - rgbd_rgb_joint
  - rgbd_rgb_optical_joint
  - wrist_left_ft_joint
  - wrist_left_tool_joint
  - wrist_right_ft_joint
  - wrist_right_tool_joint
  limits:
    leg_left_5_joint:
      velocity: 5.8
      effort: 160.0
    leg_left_4_joint:
      velocity: 7.0
      effort: 300.0
    leg_left_3_joint:
      velocity: 5.8
      effort: 160.0
    torso_2_joint:
      velocity: 5.4
      effort: 78.0
    leg_right_3_joint:
      velocity: 5.8
      effort: 160.0
    arm_left_4_joint:
      velocity: 4.58
      effort: 17.86
    arm_right_4_joint:
      velocity: 4.58
      effort: 17.86
    leg_right_4_joint:
      velocity: 7.0
      effort: 300.0
    leg_right_5_joint:
      velocity: 5.8
      effort: 160.0
  inertia_fixes: {}
  notes:
  - 'link ''rgbd_optical_frame'' (0.01 kg) has zero inertia: taken as a point mass'
  - 'link ''wrist_right_ft_link'' (0.1 kg) has zero inertia: taken as a point mass'
  - 'link ''wrist_right_ft_tool_link'' (0.1 kg) has zero inertia: taken as a point
    mass'
  - 'link ''wrist_left_ft_link'' (0.1 kg) has zero inertia: taken as a point mass'
  - 'link ''wrist_left_ft_tool_link'' (0.1 kg) has zero inertia: taken as a point
    mass'
  warnings: []
