name: model-error-and-wholebody
title: "Lab 4 · Model error and whole-body CTP (3.5, future work)"
summary: >-
  CTP is only as good as its model. Whole-body CTP uses the arm-base coupling the decoupled one ignores;
  with a perfect model every arm axis follows e'' + Kd e' + Kp e = 0 exactly, and a model 20 % off shows
  what an imperfect model costs.
steps:
  - title: Whole-body CTP, perfect model
    text: >-
      Whole-body CTP with Kp = 100, Kd = 20 on the waist, shoulder and elbow (critically damped, natural
      frequency w = 10 rad/s) and the console's default 0.5 rad steps at t0 = 1 s. With a perfect model each
      arm axis follows e'' + Kd e' + Kp e = 0 whatever the base does, so its ITAE has a closed form:
      A (3/w² + 2/w) = 0.5 × (0.03 + 0.2) = 0.115 rad·s² for a step of A = 0.5 rad.
    setup:
      controller: ctp_wholebody
      gains: {waist: {kp: 100, kd: 20}, shoulder: {kp: 100, kd: 20}, elbow: {kp: 100, kd: 20}}
      reference: {waist: {kind: step, target: 0.5, t0: 1.0}, shoulder: {kind: step, target: 0.5, t0: 1.0},
                  elbow: {kind: step, target: -0.5, t0: 1.0}}
      sensor: {kind: ideal}
      model_scale: 1.0            # the exact model, whatever a step before left
      robot_torque_limits: false  # unlimited actuators, as the closed form assumes
    change: nothing; Run it to the end (20 s)
    check: {kind: metric, axis: shoulder, metric: itae, at_least: 0.11, at_most: 0.115, tolerance: 0.005,
            controller: ctp_wholebody}
  - title: A model 20 % off
    text: >-
      Give the controller a model whose masses, inertias and friction are all 20 % too large: "Model
      error" → model scale 1.2 in the console (or controller.model_scale over REST), then Reset and Run.
      The over-estimated gravity lifts the arm above its target: at rest M̂ Kp e = G − Ĝ, so the shoulder
      settles about 0.06 rad high (e = −(0.2/1.2) Kp⁻¹ M⁻¹ G) and its ITAE grows about a hundredfold, to
      about 12.2 rad·s² (0.115 with the right model; 6.9 at 10 % off, 16.4 at 30 %, 23.6 at 20 % too light).
      Then try it with the elbow's Kd back at 2: the over-estimated friction feeds velocity back positively
      (0.2 F M⁻¹ reaches 14 1/s, against 1.2 Kd), and the arm no longer settles at all.
    setup:  # step 1's, but the model scale is yours to set
      controller: ctp_wholebody
      gains: {waist: {kp: 100, kd: 20}, shoulder: {kp: 100, kd: 20}, elbow: {kp: 100, kd: 20}}
      reference: {waist: {kind: step, target: 0.5, t0: 1.0}, shoulder: {kind: step, target: 0.5, t0: 1.0},
                  elbow: {kind: step, target: -0.5, t0: 1.0}}
      sensor: {kind: ideal}
      robot_torque_limits: false
    change: model scale 1.2 (Model error), then Reset and Run
    check: {kind: metric, axis: shoulder, metric: itae, at_least: 11.6, at_most: 12.7, tolerance: 0.0,
            controller: ctp_wholebody}
