name: pd-vs-ctp
title: "Lab 3 · PD against CTP, with noise and actuator limits (3.3-3.4)"
summary: >-
  Computed-torque control (CTP) cancels the model's gravity and inertia, so the same step needs far
  less gain. Compare both on the shoulder, then add encoder noise, then the actuators' limits.
steps:
  - title: CTP on the same step
    text: >-
      CTP decoupled with Kp = 100, Kd = 5, the gains that left PD far short: the model cancels gravity,
      so the shoulder reaches its step and ITAE falls by about fifty times (0.18 against 9.6 rad·s²).
    setup:
      controller: ctp_decoupled
      gains: {shoulder: {kp: 100, kd: 5}}
      reference: {shoulder: {kind: step, target: 0.5, t0: 1.0}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: nothing; Run, then compare the two columns in Results
    check: {kind: metric, axis: shoulder, metric: itae, at_most: 0.5, tolerance: 0.02, controller: ctp_decoupled}
  - title: With encoder noise
    text: >-
      Quantised encoders with 3 counts of noise (thesis 3.4): CTP amplifies the noise through the
      model, PD less so. Watch the Torques tab jitter. Actuator limits are set per actuator in the
      console's "Model error and actuator limits" folder (or controller.torque_limits, N·m, over REST).
    setup:
      controller: ctp_decoupled
      reference: {shoulder: {kind: step, target: 0.5, t0: 1.0}}
      sensor: {kind: encoder, noise_counts: 3}
      model_scale: 1.0
      robot_torque_limits: false
    change: try the preset "PD tuned with noise" against CTP
    check: {kind: finished, controller: ctp_decoupled}
  - title: With the actuators' limits
    text: >-
      Now the robot's own peak torques (waist 3.0, shoulder 5.6, elbow 4.8 N·m; wheels 6.04 N·m a side)
      saturate every actuator, noise off. At the step CTP asks the shoulder for M Kp e + G, about 12 N·m,
      twice what it has: while an actuator saturates the model no longer cancels the dynamics, and the
      loops are only as stable as their own damping. The elbow's Kp = 50, Kd = 2 (damping ratio 0.14)
      is not enough: the shoulder cannot reach its step and the elbow swings away (ITAE above 100).
      Raise the elbow's Kd to 14 (damping ratio 1) and run again: CTP settles, and with the same limits
      it still beats PD's 9.7 rad·s² on the shoulder. Watch the Torques tab's "saturated" marks.
    setup:
      controller: ctp_decoupled
      gains: {shoulder: {kp: 100, kd: 5}}
      reference: {shoulder: {kind: step, target: 0.5, t0: 1.0}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: true
    change: the elbow's Kd from 2 to 14 (Gains), then Reset and Run
    check: {kind: metric, axis: shoulder, metric: itae, at_most: 9.5, tolerance: 0.0, controller: ctp_decoupled}
