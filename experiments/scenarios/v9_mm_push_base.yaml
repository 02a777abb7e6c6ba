name: v9_mm_push_base
description: >-
  Thesis 2.3.3 test 3. At rest with the arm hanging, a 1 N force along the
  base's heading from 3.0 s to 3.1 s: the base moves and stops; shoulder and
  elbow are disturbed briefly.
model: mobile_manipulator
initial:
  positions: {waist: 0.0, shoulder: -1.5707963267948966, elbow: 0.0}
disturbances:
  - {kind: axis, axis: base_linear, magnitude: 1.0, t0: 3.0, t1: 3.1}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
