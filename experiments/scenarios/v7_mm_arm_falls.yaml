name: v7_mm_arm_falls
description: >-
  Thesis 2.3.3 test 1. The whole mobile manipulator at rest, the arm released
  from horizontal: the falling arm pushes the base back and forth; when the
  arm has settled the base is at rest again.
model: mobile_manipulator
initial:
  positions: {waist: 0.0, shoulder: 0.0, elbow: 0.0}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
