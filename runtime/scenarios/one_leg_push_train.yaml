# Training variant of one_leg_push for tuning law: capture (zmpguard.codegen.capture): the
# same leaning posture, motion, gains and constraints, but the frontal push lands at the head
# (0.35 m above the shoulder) half a second later (t = 2.5 s), and the swing-heel push at 4.5 s.
# See one_leg_push_midfoot_train.yaml.
#
name: one_leg_push_train
robot: humanoid8
description: training variant of one_leg_push (head push at 2.5 s) for tuning law capture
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
              velocity_limits: true, torque_limits: true, input_limits: false, zmp_moment: true}
pushes:
  - {t: 2.5, point: head, impulse: [-36.0, 0.0]}
  - {t: 4.5, point: swing_heel, impulse: [4.2, 0.0]}
