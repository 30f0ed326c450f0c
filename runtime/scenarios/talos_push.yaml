# Push recovery on one leg for the bundled sagittal Talos (codegen/robots/talos.yaml,
# imported from example-robot-data's talos_reduced.urdf). Stance: the left sole;
# the right leg is lifted (hip -0.6..-0.9 rad, knee 1.0..1.3 rad). Joint values
# are the URDF's (knee flexion positive, hip/ankle flexion negative).
#
# The robot moves from an initial posture with its CoM over x = 0.0 m (the
# support is [-0.107, 0.096] m along the sole) to a final forward lean with the
# CoM over x = 0.04 m: the stance ankle angles were solved for these CoM
# positions, the other joints chosen by hand within the URDF limits. Pushes: 30
# N s backward (-x) at the left shoulder (arm_left_1_link origin) at t = 2 s, 3
# N s forward at the swing sole at t = 4 s. Weighted law (17): w = 0.5 at the
# stance ankle, 15 at the elbows (arm_*_4), 1 elsewhere. Gains: triple pole at
# -7 rad/s; K = 100 1/s (the import's default, the URDF has no motor model).
#
# `zmpguard limit talos --law weighted --law off` bisects the shoulder push:
# about 33 N s with invariance control, 16 N s without.
name: talos_push
robot: talos
duration: 6.0
dt: 0.001
postures:
  initial: {leg_left_5_joint: -0.2156, leg_left_4_joint: 0.5, leg_left_3_joint: -0.3, torso_2_joint: 0.05, arm_left_4_joint: -0.5,
    arm_right_4_joint: -0.5, leg_right_3_joint: -0.6, leg_right_4_joint: 1.0, leg_right_5_joint: -0.4}
  final: {leg_left_5_joint: -0.2931, leg_left_4_joint: 0.7, leg_left_3_joint: -0.6, torso_2_joint: 0.25, arm_left_4_joint: -0.8,
    arm_right_4_joint: -0.8, leg_right_3_joint: -0.9, leg_right_4_joint: 1.3, leg_right_5_joint: -0.4}
start: initial
trajectory:
- {posture: final, start: 0.3, duration: 1.5}
gains: {omega: 7.0}
controller:
  law: weighted
  weights: {leg_left_5_joint: 0.5, arm_left_4_joint: 15.0, arm_right_4_joint: 15.0, torso_2_joint: 1.0}
  switching: predictive
  gamma: 0.0
  sing_tol: 1.0e-12
bounds: [-0.107, 0.096]
pushes:
- t: 2.0
  point: arm_left_1_link
  impulse: [-30.0, 0.0]
- t: 4.0
  point: right_sole_link
  impulse: [3.0, 0.0]
description: 'Sagittal Talos balancing on the left leg: 30 N s at the shoulder, 3 N s at the swing sole'
