# yaml-language-server: $schema=../schemas/spatial_scenario.schema.json
# talos3d on its left sole, the right leg lifted; a 20 N s push forward at the torso (1.13 m): the ZMP runs to the toe edge.
# The stance hip and ankle roll and pitch were solved (Newton on the CoM, CasADi AD,
# offline) so that the CoM stands over (5, 0) mm of the sole, the polygon's centre.
name: one_foot_frontal
model: spatial
robot: talos3d
description: 'a 20 N s push forward at the torso (1.13 m): the ZMP runs to the toe edge'
duration: 3.0
dt: 0.001
posture:
  leg_left_6_joint: 0.133474
  leg_left_5_joint: -0.235459
  leg_left_4_joint: 0.5
  leg_left_3_joint: -0.264541
  leg_left_2_joint: -0.133474
  arm_left_2_joint: 0.25
  arm_left_4_joint: -0.5
  arm_right_2_joint: -0.25
  arm_right_4_joint: -0.5
  leg_right_3_joint: -0.6
  leg_right_4_joint: 1.2
  leg_right_5_joint: -0.6
gains: {omega: 7.0}
controller:
  law: capture
  switching: predictive
  # law capture's joint weights (the diagonal of W), chosen on the training scenarios
  # one_foot_{frontal,lateral}_train only: the best of 24 random log-uniform vectors (seed 1; legs and
  # torso 0.2-5, arms 0.5-30) by the sum of the two training push limits (own plant, +-1 N s):
  # 57 N s against 51 N s with W = I
  capture:
    weights: {leg_left_6_joint: 3.27, leg_left_5_joint: 0.23, leg_left_4_joint: 1.79, leg_left_3_joint: 0.82, leg_left_2_joint: 0.76, leg_left_1_joint: 1.95, torso_1_joint: 0.54, torso_2_joint: 1.04, arm_left_1_joint: 1.45, arm_left_2_joint: 2.48, arm_left_3_joint: 4.44, arm_left_4_joint: 0.95, arm_right_1_joint: 1.55, arm_right_2_joint: 2.8, arm_right_3_joint: 3.46, arm_right_4_joint: 13.23, leg_right_1_joint: 1.58, leg_right_2_joint: 1.22, leg_right_3_joint: 3.29, leg_right_4_joint: 0.38, leg_right_5_joint: 0.28, leg_right_6_joint: 0.71}
constraints: {margin: 0.005, enabled: [contact, friction, position, torque], f_min: 10.0, mu: 0.8, mu_yaw: 0.05}
pushes:
  - {t: 0.2, point: torso_2_link, impulse: [20.0, 0.0, 0.0]}
