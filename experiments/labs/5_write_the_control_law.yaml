name: write-the-control-law
title: "Lab 5 · Write the control law"
summary: >-
  Write the controller yourself in the "My controller" folder (docs/custom_law.md): first PD with gravity
  compensation, then computed torque by hand, then a law of your own that beats PD on a coupled manoeuvre
  with the robot's torque limits on. Each law runs in the same 1 kHz loop as the built-in ones; the checks
  are a closed form, the built-in law's own torque, and PD's run on the same manoeuvre.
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
      0.2) = 0.115 rad·s² for the 0.5 rad step at t0 = 1 s. The check also evaluates your law and the
      built-in whole-body CTP on states sampled from your run: their torques must agree within 1e-9 (relative),
      which only the same law does. A law without h(q, qd), or PD, misses both.
    setup:
      controller: custom
      law: "tau = kp*e + kd*de"
      gains: {waist: {kp: 100, kd: 20}, shoulder: {kp: 100, kd: 20}, elbow: {kp: 100, kd: 20}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: "the law: a = qdd_ref + kd*de + kp*e, tau = M(q) @ a + h(q, qd) + friction*qd; Use, Reset, Run"
    check: {kind: law_matches, matches: ctp_wholebody, within: 1.0e-9, axis: shoulder, metric: itae,
            at_least: 0.11, at_most: 0.115, tolerance: 0.005, controller: custom}
  - title: Beat PD on a coupled manoeuvre
    text: >-
      The base turns 1.2 rad at the traction limit in the middle of a shoulder swing, a 0.2 kg payload in the
      gripper, every actuator saturating at the robot's own limit (the coupling study's largest coupling,
      docs/coupling.md). The step loads a law that is PD through the mass matrix, tau = M(q) @ (kp*e + kd*de),
      with Kp = 400, Kd = 40 on every axis. Write a law of your own whose ITAE summed over the five axes is
      at least 1 % below PD's on the same manoeuvre, same limits and same ideal sensors. PD's bar is the better
      of its two runs: with the coupling study's PD gains (the same poles on each axis's own inertia) and with
      your Kp and Kd, so a law that is PD with other gains does not pass. Think of what the arm feels when the
      base turns under it, and of what the wheels can give.
    setup:
      manoeuvre: turn_traction_arm_swing
      controller: custom
      law: "tau = M(q) @ (kp*e + kd*de)"
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: true
    change: "the law: your own; Use in this session, Reset, Run"
    check: {kind: beats, than: pd, margin: 0.01, controller: custom}
