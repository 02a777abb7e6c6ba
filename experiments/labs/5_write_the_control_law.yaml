name: write-the-control-law
title: "Lab 5 · Write the control law"
summary: >-
  Write the controller yourself in the "My controller" folder (docs/custom_law.md): first PD with gravity
  compensation, then computed torque by hand. Each law runs in the same 1 kHz loop as the built-in ones, and
  each check is a closed form the right law meets and a wrong one misses.
steps:
  - title: PD with gravity compensation
    text: >-
      The step starts from plain PD written as a law, tau = kp*e + kd*de (shoulder Kp = 100, Kd = 5, ideal
      sensor, unlimited actuators). Run it: under gravity PD settles where kp e balances the gravity torque,
      off the 0.5 rad target by about G(q)/Kp, and that steady offset makes the shoulder's ITAE grow with
      t². Add the model's gravity, tau = kp*e + kd*de + G(q), press "Use in this session", Reset and Run.
      The offset is gone, and only the transient's ITAE is left (below 0.2 rad·s²).
    setup:
      controller: custom
      law: "tau = kp*e + kd*de"
      gains: {waist: {kp: 100, kd: 10}, shoulder: {kp: 100, kd: 5}, elbow: {kp: 50, kd: 2}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: "the law: add + G(q); Use in this session, Reset, Run"
    check: {kind: metric, axis: shoulder, metric: itae, at_most: 0.2, controller: custom}
  - title: Computed torque by hand
    text: >-
      Now write the computed-torque law yourself: the desired acceleration a = qdd_ref + kd*de + kp*e, and
      tau = M(q) @ a + h(q, qd) + friction*qd (the model's mass matrix, bias and viscous friction). With Kp =
      100 and Kd = 20 (critically damped, w = 10 rad/s) every arm axis then follows e'' + Kd e' + Kp e = 0
      whatever the base does, and its ITAE has the closed form of lab 4: A (3/w² + 2 t0/w) = 0.5 × (0.03 +
      0.2) = 0.115 rad·s² for the 0.5 rad step at t0 = 1 s. A law without h(q, qd), or PD, misses it.
    setup:
      controller: custom
      law: "tau = kp*e + kd*de"
      gains: {waist: {kp: 100, kd: 20}, shoulder: {kp: 100, kd: 20}, elbow: {kp: 100, kd: 20}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: "the law: a = qdd_ref + kd*de + kp*e, tau = M(q) @ a + h(q, qd) + friction*qd; Use, Reset, Run"
    check: {kind: metric, axis: shoulder, metric: itae, at_least: 0.11, at_most: 0.115, tolerance: 0.005,
            controller: custom}
