name: v4_base_forward
description: >-
  Thesis 2.3.2 test 1. +1 N*m on both wheels: the base drives forward and its
  speed rises to a terminal value set by the linear friction Cv.
model: base
controller:
  kind: none
  open_loop_torques: {tau_r: 1.0, tau_l: 1.0}
timing: {duration: 10.0, control: discrete, rate_hz: 1000}
