# yaml-language-server: $schema=../schemas/spatial_scenario.schema.json
# g1 (Unitree G1 29-DoF) on its left foot, the right leg lifted; a 4 N s push forward at the torso: the ZMP runs to the toe edge.
# 4 N s lies inside the bundled law's limits with the per-edge margins (nearest: 4.2 N s own plant, 4.7 on
# MuJoCo; docs/spatial.md, the g1 section): invariance control recovers it with the sole flat on both,
# nominal control alone tips on MuJoCo. (6 N s, the push before the margins, is beyond nearest's limit.)
# The stance ankle and hip roll and pitch were solved (Newton on the CoM, offline) so that
# the CoM stands over (35, 0) mm of the sole, the polygon's centre, the torso upright.
name: g1_one_foot_frontal
model: spatial
robot: g1
description: 'a 4 N s push forward at the torso: the ZMP runs to the toe edge'
duration: 3.0
dt: 0.001
posture:
  left_ankle_roll_joint: 0.20531
  left_ankle_pitch_joint: -0.130443
  left_knee_joint: 0.3
  left_hip_roll_joint: -0.20531
  left_hip_pitch_joint: -0.169557
  right_hip_pitch_joint: -0.6
  right_knee_joint: 1.2
  right_ankle_pitch_joint: -0.6
  left_shoulder_roll_joint: 0.25
  left_elbow_joint: 0.5
  right_shoulder_roll_joint: -0.25
  right_elbow_joint: 0.5
gains: {omega: 7.0}
controller: {law: nearest, switching: predictive}
# margin_ratio: each edge keeps max(5 mm, 0.25 x its distance from the sole's centroid): toe 20.6 mm,
# heel 21.9 mm, sides 6.9 mm. MuJoCo's soft contact answers the ZMP's excursion with a transient that
# scales with it (docs/spatial.md, the g1 section); 0.25 is the smallest of 0.15..0.35 that kept the sole
# flat in every recovered TRAINING push (torso at 180, -45 and 45 deg, 1-8 N s, nearest and capture).
constraints: {margin: 0.005, margin_ratio: 0.25, enabled: [contact, friction], f_min: 5.0, mu: 0.8, mu_yaw: 0.05}
pushes:
  - {t: 0.2, point: torso_link, impulse: [4.0, 0.0, 0.0]}
