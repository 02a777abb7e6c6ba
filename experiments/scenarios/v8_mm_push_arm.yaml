name: v8_mm_push_arm
description: >-
  Thesis 2.3.3 test 2. At rest with the arm hanging, a 3 N horizontal force
  pushes the middle of link 3 forward from 3.0 s to 3.1 s: shoulder and elbow
  deflect and return, the base moves slightly and holds.
model: mobile_manipulator
initial:
  positions: {waist: 0.0, shoulder: -1.5707963267948966, elbow: 0.0}
disturbances:
  - {kind: body, body: elbow_link, force: [3.0, 0.0, 0.0], point: com, t0: 3.0, t1: 3.1}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
