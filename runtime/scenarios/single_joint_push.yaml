# The single-joint robot of Sec. V-A, held upright by the nominal controller and
# pushed at the tip. Invariance control keeps the ZMP in [-0.1, 0.1] m; one
# joint means the corrective control is unique (eq. (13)).
name: single_joint_push
robot: single_joint
description: Single-joint robot held upright, pushed at the tip
duration: 3.0
dt: 0.001
start: {ankle: 0.0}
trajectory: []
gains: {omega: 10.0}
controller: {law: nearest, switching: predictive}
bounds: [-0.1, 0.1]
pushes:
  - {t: 0.5, point: tip, impulse: [0.3, 0.0]}
  - {t: 1.5, point: tip, impulse: [-0.3, 0.0]}
