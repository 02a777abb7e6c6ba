name: v3_arm_elbow_pulse
description: >-
  Thesis 2.3.1 test 3. The arm hangs at rest; a 0.04 N*m torque acts on the
  elbow joint (link 3) from 3.0 s to 3.1 s. Shoulder and elbow deflect and
  return; the waist is unaffected.
model: arm
initial:
  positions: {waist: 0.0, shoulder: -1.5707963267948966, elbow: 0.0}
disturbances:
  - {kind: axis, axis: elbow, magnitude: 0.04, t0: 3.0, t1: 3.1}
timing: {duration: 30.0, control: discrete, rate_hz: 1000}
