# one_leg_push with the final posture's CoM over mid-foot (x = 0.150 m from the heel)
# instead of the forward lean (0.245 m): the same motion, gains, constraints and pushes,
# and the paper's weighted law as in one_leg_push_paper; only the final stance ankle angle differs (0.1082 rad, solved so that the
# final CoM sits at x = 0.150 m). The greedy ZMP laws recover about 26 N s at the
# shoulder here; law: capture (zmpguard.codegen.capture) is meant for this posture.
#
# The paper's Sec. V-B scenario on humanoid8: balancing on one leg, moving from
# an initial to a final posture, pushed at t = 2.0 s frontally at the shoulder
# (42 N s, pointing backward: -x) and at t = 4.0 s from behind at the swing heel
# (4.2 N s, pointing forward: +x). Weighted corrective law (17) with
# w_ankle = 0.5, w_shoulder = w_elbow = 15, others 1; ZMP bounds = the stance
# foot's support [0, 0.3] m.
#
# Postures (rad, signs as in humanoid8.yaml). Both stand on the stance leg with
# the swing foot lifted and level (about 9 cm and 15 cm above the ground). The
# stance ankle angle was solved so that the CoM sits over x = 0.15 m (mid-foot)
# in the initial posture and over x = 0.245 m in the final one: a forward lean,
# what one adopts when a push from the front is expected. With the CoM over
# mid-foot the 42 N s push is not recoverable by this (or any ZMP-only)
# strategy: the CoM passes over the heel while the ZMP is held at the heel
# (see the README's notes on the push limit).
#
# Gains: jerk-form computed torque with a triple pole at -omega, omega = 7 rad/s
# (KP = 343 1/s^3, KD = 147 1/s^2, KA = 21 1/s): stiff enough to reach the final
# posture within 0.01 rad by t = 6 s, soft enough that the rebound after the
# push does not throw the ZMP against the toe. Motor constants K = 100 1/s come
# from the robot description. dt = 1 ms, RK4, v held over each step.
name: one_leg_push_midfoot
robot: humanoid8
description: one_leg_push with the final CoM over mid-foot (0.15 m) instead of leaning (0.245 m)
duration: 6.0
dt: 0.001
postures:
  initial: {stance_ankle: 0.1096, stance_knee: -0.15, stance_hip: 0.15, swing_hip: -0.5,
            swing_knee: 0.9, swing_ankle: -0.5, shoulder: -0.2, elbow: -0.4}
  final: {stance_ankle: 0.1082, stance_knee: -0.25, stance_hip: 0.35, swing_hip: -0.9,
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
# the joint position, speed and motor torque limits of the robot description.
constraints: {zmp_margin: 0.005, friction: 0.6, min_normal_force: 50.0, joint_limits: true,
              velocity_limits: true, torque_limits: true, input_limits: false}
pushes:
  - {t: 2.0, point: shoulder, impulse: [-42.0, 0.0]}
  - {t: 4.0, point: swing_heel, impulse: [4.2, 0.0]}
# On a real robot (zmpguard.runtime.setup.estimation): the generalised-momentum observer of the
# unmodelled joint torques (masses, CoMs, inertias that differ from the description), a measured ground
# wrench fused when the Controller is given one, no known delay, no robust margin. The defaults:
# observer_gain 20 1/s, impulse_speed 0.05 m/s, impulse_hold 0.1 s, wrench_gain 20 1/s, source links.
# zmpguard's own plant is the model itself: simulate and the studies on it do not use the block.
estimation: {}
