# The single-joint robot of the paper's Sec. V-A (Fig. 4): a foot of length
# b = 0.2 m (support [-0.1, 0.1] m, ankle at x = 0 on the ground) with mass
# m1 = 0.3 kg, and one link of length l = 0.4 m modelled as a point mass
# m2 = 0.6 kg at its tip. alpha = q is the link's deflection from the vertical,
# positive toward +x. Its ZMP is the paper's eq. (24).
name: single_joint
description: Paper Sec. V-A single-joint robot (point mass on a massless link over a 0.2 m foot)
gravity: 9.81
support: [-0.1, 0.1]
links:
  - name: foot
    mass: 0.3
    com: [0.0, 0.0]
    inertia: 0.0
    points: {heel: [-0.1, 0.0], toe: [0.1, 0.0]}
  - name: pendulum
    parent: foot
    joint: {name: ankle, origin: [0.0, 0.0], axis: y, limits: [-3.14159, 3.14159], K: 100.0}
    mass: 0.6
    com: [0.0, 0.4]
    inertia: 0.0
    points: {tip: [0.0, 0.4]}
