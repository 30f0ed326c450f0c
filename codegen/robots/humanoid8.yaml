# humanoid8: the paper's Fig. 1 robot (Sec. V-B), a planar 8-DoF humanoid
# balancing on one leg. 76 kg, 1.90 m.
#
# Segment data from D. A. Winter, "Biomechanics and Motor Control of Human
# Movement", Table 4.1 (segment mass / total mass, CoM / segment length from the
# proximal end, radius of gyration about the CoM / segment length) and the body
# segment lengths as fractions of the height H (Winter's Fig. 4.1):
#
#   segment              mass   CoM(prox)  r_g(CoM)  length        here (H = 1.90 m, M = 76 kg)
#   foot                 0.0145 0.50       0.475     0.152 H       1.102 kg, l 0.289 m
#   leg (shank)          0.0465 0.433      0.302     0.246 H       3.534 kg, l 0.4674 m
#   thigh                0.100  0.433      0.323     0.245 H       7.600 kg, l 0.4655 m
#   trunk-head-neck      0.578  0.66       0.503     0.288 H (*)   43.928 kg, l 0.5472 m
#   upper arm (x2)       0.028  0.436      0.322     0.186 H       4.256 kg, l 0.3534 m
#   forearm+hand (x2)    0.022  0.682      0.468     0.146 H (**)  3.344 kg, l 0.2774 m
#   (*) greater trochanter to glenohumeral joint; (**) elbow to wrist, the hand
#   (0.108 H) adds to the reach; ankle height 0.039 H = 0.074 m.
# Inertia about the CoM = mass * (r_g * length)^2. Both arms are lumped into one.
# The masses add to 76.000 kg.
#
# Geometry: the stance foot is the world frame, heel at x = 0, toe at x = 0.3 m
# (support [0, 0.3]), the stance ankle at (0.07, 0.074). At q = 0 the robot
# stands upright with the swing leg hanging straight down beside the stance leg
# and the arm hanging down. Joint order (= q): stance ankle, knee, hip (stance
# thigh to trunk), swing hip, swing knee, swing ankle, shoulder, elbow.
#
# Signs (a positive angle turns +z toward +x about +y): an upward link leans
# forward for a positive angle, a downward link (swing leg, arm) swings its tip
# backward. So: stance-knee flexion < 0, trunk forward lean (hip flexion) > 0,
# swing-hip flexion (knee forward) < 0, swing-knee flexion > 0, arm raised
# forward < 0, elbow flexion < 0. Limits are anatomical ranges in these signs.
# Speed limits (10 rad/s) and motor torque limits (effort_limit, N m) are those of
# a strong human of this size, well above what the push scenario needs.
# K = 100 1/s (10 ms motor time constant) for every joint.
name: humanoid8
description: Paper Fig. 1 planar humanoid, 8 joints, Winter's anthropometric table (76 kg, 1.90 m)
gravity: 9.81
support: [0.0, 0.3]
links:
  - name: stance_foot
    mass: 1.102
    com: [0.14, 0.035]
    inertia: 0.020744
    points: {heel: [0.0, 0.0], toe: [0.3, 0.0], stance_ankle: [0.07, 0.074]}
  - name: stance_shank
    parent: stance_foot
    joint: {name: stance_ankle, origin: [0.07, 0.074], axis: y, limits: [-0.8, 0.8], K: 100.0, velocity_limit: 10.0, effort_limit: 250.0}
    mass: 3.534
    com: [0.0, 0.265]
    inertia: 0.070410
    points: {stance_knee: [0.0, 0.4674]}
  - name: stance_thigh
    parent: stance_shank
    joint: {name: stance_knee, origin: [0.0, 0.4674], axis: y, limits: [-2.3, 0.05], K: 100.0, velocity_limit: 10.0, effort_limit: 250.0}
    mass: 7.6
    com: [0.0, 0.2639]
    inertia: 0.171822
    points: {hip: [0.0, 0.4655]}
  - name: trunk
    parent: stance_thigh
    joint: {name: stance_hip, origin: [0.0, 0.4655], axis: y, limits: [-0.5, 2.0], K: 100.0, velocity_limit: 10.0, effort_limit: 250.0}
    mass: 43.928
    com: [0.0, 0.3612]
    inertia: 3.327588
    points: {shoulder: [0.0, 0.5472], head: [0.0, 0.8931]}
  - name: swing_thigh
    parent: trunk
    joint: {name: swing_hip, origin: [0.0, 0.0], axis: y, limits: [-2.0, 0.5], K: 100.0, velocity_limit: 10.0, effort_limit: 150.0}
    mass: 7.6
    com: [0.0, -0.2016]
    inertia: 0.171822
    points: {swing_knee: [0.0, -0.4655]}
  - name: swing_shank
    parent: swing_thigh
    joint: {name: swing_knee, origin: [0.0, -0.4655], axis: y, limits: [-0.05, 2.3], K: 100.0, velocity_limit: 10.0, effort_limit: 100.0}
    mass: 3.534
    com: [0.0, -0.2024]
    inertia: 0.070410
    points: {swing_ankle: [0.0, -0.4674]}
  - name: swing_foot
    parent: swing_shank
    joint: {name: swing_ankle, origin: [0.0, -0.4674], axis: y, limits: [-1.6, 0.9], K: 100.0, velocity_limit: 10.0, effort_limit: 50.0}
    mass: 1.102
    com: [0.07, -0.039]
    inertia: 0.020744
    points: {swing_heel: [-0.07, -0.074], swing_toe: [0.23, -0.074]}
  - name: upper_arm
    parent: trunk
    joint: {name: shoulder, origin: [0.0, 0.5472], axis: y, limits: [-3.0, 1.0], K: 100.0, velocity_limit: 10.0, effort_limit: 60.0}
    mass: 4.256
    com: [0.0, -0.1541]
    inertia: 0.055120
    points: {elbow: [0.0, -0.3534]}
  - name: forearm
    parent: upper_arm
    joint: {name: elbow, origin: [0.0, -0.3534], axis: y, limits: [-2.6, 0.4], K: 100.0, velocity_limit: 10.0, effort_limit: 40.0}
    mass: 3.344
    com: [0.0, -0.1892]
    inertia: 0.056350
    points: {hand: [0.0, -0.4826]}
