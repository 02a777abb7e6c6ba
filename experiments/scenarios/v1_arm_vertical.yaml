name: v1_arm_vertical
description: >-
  Thesis 2.3.1 test 1. The arm stands straight up (th2 = pi/2, th3 = 0), no
  torque, joint friction on. It holds until round-off tips it, then swings and
  settles hanging down; the waist does not move.
model: arm
initial:
  positions: {waist: 0.0, shoulder: 1.5707963267948966, elbow: 0.0}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
