name: trust-the-model
title: "Lab 1 · Trust the model: the thesis's checks (2.3)"
summary: >-
  Before any controller, the simulated robot must fall, swing, roll and turn as the equations say.
  Each step loads one of the thesis's checks; read what it should show, run it, and compare.
steps:
  - title: The arm falls from vertical
    text: >-
      The arm starts exactly upright with no torque. It should stay up for the first second (within
      1e-6 rad) until round-off tips it, then fall, swing and come to rest hanging: shoulder at -pi/2
      and elbow straight within 5e-3 rad. Press "Load this step", watch, then "Check my result".
    setup: {test: v1_arm_vertical}
    change: nothing; watch the shoulder plot settle at -1.571 rad
    check: {kind: check_passed}
  - title: Both wheels forward
    text: >-
      +1 N·m on both wheels. The base drives straight and its speed rises as a first-order lag to the
      terminal speed (tau_r/2R_r + tau_l/2R_l)/C_v, held to 0.1 %. The camera follows the base.
    setup: {test: v4_base_forward}
    change: nothing; note the terminal speed in Results
    check: {kind: check_passed}
  - title: Turn in place
    text: >-
      Opposite wheel torques: the base turns in place (its centre moves less than 1e-9 m),
      counter-clockwise, at the terminal rate L(tau_r/2R_r - tau_l/2R_l)/C_w within 0.1 %.
    setup: {test: v6_base_turn}
    change: nothing
    check: {kind: check_passed}
  - title: An impulse on the base
    text: >-
      1 N along the heading for 0.1 s: the base slides by impulse / C_v (within 2e-4 m + 0.1 %) and stops;
      the arm on top is shaken. Momentum is the number to trust here.
    setup: {test: v9_mm_push_base}
    change: nothing
    check: {kind: check_passed}
