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
  # law capture with W = I: chosen on the training scenarios one_foot_{frontal,lateral}_train only,
  # by the summed training push limits on MuJoCo (sole free, the verdict of the targets): W = I
  # 21.75 + 17.25 = 39.0 N s against 20.25 + 12.0 = 32.25 N s for the best of 24 random weight
  # vectors on the own plant (57 against 51 N s there). fail_margin: the failure criterion's
  # margin, chosen with its capture-point dwell and posture rate (zmpguard.runtime.running.criterion)
  # on the Monte Carlo's training seed 1 only (620 pushes, own plant): of the settings with precision
  # >= 0.96 and recall >= 0.97 there, the longest median warning before late falls (docs/spatial.md).
  capture: {fail_margin: 0.04}
constraints: {margin: 0.005, enabled: [contact, friction, position, torque], f_min: 10.0, mu: 0.8, mu_yaw: 0.05}
pushes:
  - {t: 0.2, point: torso_2_link, impulse: [20.0, 0.0, 0.0]}
