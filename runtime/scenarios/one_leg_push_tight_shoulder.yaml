# one_leg_push_paper (the weighted law) with a tight shoulder: the arm may not swing forward
# of -0.5 rad (it swings to about -0.63 rad in one_leg_push_paper), so the corrective control has
# to find the rest of the ZMP correction in the trunk and the legs. Compare
# `zmpguard limit humanoid8 --scenario one_leg_push_tight_shoulder` with and
# without `joint_limits`.
name: one_leg_push_tight_shoulder
robot: humanoid8
description: one_leg_push_paper with the shoulder limited to [-0.5, 1.0] rad
duration: 6.0
dt: 0.001
postures:
  initial: {stance_ankle: 0.1096, stance_knee: -0.15, stance_hip: 0.15, swing_hip: -0.5,
            swing_knee: 0.9, swing_ankle: -0.5, shoulder: -0.2, elbow: -0.4}
  final: {stance_ankle: 0.2002, stance_knee: -0.25, stance_hip: 0.35, swing_hip: -0.9,
          swing_knee: 1.2, swing_ankle: -0.6, shoulder: -0.4, elbow: -0.6}
start: initial
trajectory:
  - {posture: final, start: 0.3, duration: 1.5}
gains: {omega: 7.0}
controller:
  law: weighted
  weights: {stance_ankle: 0.5, shoulder: 15.0, elbow: 15.0}
  switching: predictive
  gamma: 0.0
  sing_tol: 1.0e-12
  # law: capture weighs the joints of its QP by these instead (zmpguard.codegen.capture:
  # chosen on one_leg_push_train and one_leg_push_midfoot_train only)
  capture:
    weights: {stance_ankle: 1.0, stance_knee: 0.36, stance_hip: 2.8, swing_hip: 0.59,
              swing_knee: 1.8, swing_ankle: 0.4, shoulder: 2.1, elbow: 2.4}
bounds: [0.0, 0.3]
# The conditions the controller keeps besides the ZMP (zmpguard.codegen.control):
# the ZMP 5 mm inside each edge of the foot (a foot that does not rock onto its
# heel), a loaded foot (f_z >= 50 N) that does not slip (|f_x| <= 0.6 f_z), and
# the joint position, speed and motor torque limits of the robot description;
# zmp_moment keeps the ZMP bounds in sampled time also when a joint limit brakes hard.
constraints: {zmp_margin: 0.005, friction: 0.6, min_normal_force: 50.0, joint_limits: true,
              velocity_limits: true, torque_limits: true, input_limits: false, zmp_moment: true,
              limits: {shoulder: [-0.5, 1.0]}}
pushes:
  - {t: 2.0, point: shoulder, impulse: [-42.0, 0.0]}
  - {t: 4.0, point: swing_heel, impulse: [4.2, 0.0]}
# On a real robot (zmpguard.runtime.setup.estimation): the generalised-momentum observer of the
# unmodelled joint torques (masses, CoMs, inertias that differ from the description), a measured ground
# wrench fused when the Controller is given one, no known delay, no robust margin. The defaults:
# observer_gain 20 1/s, impulse_speed 0.05 m/s, impulse_hold 0.1 s, wrench_gain 20 1/s, source links.
# zmpguard's own plant is the model itself: simulate and the studies on it do not use the block.
estimation: {}
