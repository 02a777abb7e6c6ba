name: model-error-and-wholebody
title: "Lab 4 · Model error and whole-body CTP (3.5, future work)"
summary: >-
  CTP is only as good as its model. Whole-body CTP uses the arm-base coupling the decoupled one ignores;
  a wrong model (controller.model_scale over REST) shows what an imperfect model costs.
steps:
  - title: Whole-body CTP
    text: >-
      Whole-body CTP on every axis with the console's default steps: the base's motion no longer
      disturbs the arm, since the coupling is in the model.
    setup:
      controller: ctp_wholebody
    change: nothing; Run it to the end
    check: {kind: finished, controller: ctp_wholebody}
  - title: A model 20 % off
    text: >-
      Load the same run with controller.model_scale = 1.2 (the model's masses and inertias 20 % too
      large) through PUT /sessions/{id}/scenario (see the README's REST examples), run it, and compare
      the shoulder's ITAE with the last run in Results. A PD loop does not care; CTP's error grows with
      the model error.
    change: controller.model_scale over REST
    check: {kind: metric, axis: shoulder, metric: itae, at_most: 5.0, tolerance: 0.1, controller: ctp_wholebody}
