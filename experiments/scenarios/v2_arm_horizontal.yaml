name: v2_arm_horizontal
description: >-
  Thesis 2.3.1 test 2. The arm is released stretched out horizontally (all
  angles 0), no torque: it swings, the joint friction damps it, and it comes
  to rest hanging down.
model: arm
initial:
  positions: {waist: 0.0, shoulder: 0.0, elbow: 0.0}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
