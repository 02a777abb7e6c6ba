name: tune-pd-by-itae
title: "Lab 2 · Tune PD by ITAE on the shoulder (3.2)"
summary: >-
  ITAE (integral of t·|error| dt) punishes errors that last. Tune the shoulder's Kp and Kd to bring it
  down, as the thesis's grid search does (mmlab tune --axis shoulder draws the heat map).
steps:
  - title: The starting point
    text: >-
      PD with Kp = 100, Kd = 5 on the shoulder. Gravity holds the shoulder short of its 0.5 rad step
      (PD has no gravity term), so the error lasts and ITAE is large (about 9.6 rad·s² over 20 s).
    setup:
      controller: pd
      gains: {shoulder: {kp: 100, kd: 5}}
      reference: {shoulder: {kind: step, target: 0.5, t0: 1.0}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: nothing; press Run and let it finish
    check: {kind: finished, controller: pd}
  - title: Bring the ITAE down
    text: >-
      Raise the shoulder's Kp (the offset shrinks as 1/Kp) and add Kd to damp the overshoot. The heat
      map of mmlab tune shows the valley; near Kp = 1000, Kd = 30 the ITAE is about 1 rad·s². Too stiff a
      Kp for the 1 kHz loop diverges: the warning above the controls says when.
    setup:  # step 1's, but your gains: the check counts a run of this reference, model and sensor only
      controller: pd
      reference: {shoulder: {kind: step, target: 0.5, t0: 1.0}}
      sensor: {kind: ideal}
      model_scale: 1.0
      robot_torque_limits: false
    change: shoulder Kp and Kd, then Reset and Run
    check: {kind: metric, axis: shoulder, metric: itae, at_most: 1.5, tolerance: 0.05, controller: pd}
