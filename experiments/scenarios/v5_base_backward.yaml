name: v5_base_backward
description: >-
  Thesis 2.3.2 test 2. -1 N*m on both wheels with the base heading pi/4: it
  drives backwards along the pi/4 line.
model: base
initial:
  positions: {base_angular: 0.7853981633974483}
controller:
  kind: none
  open_loop_torques: {tau_r: -1.0, tau_l: -1.0}
timing: {duration: 10.0, control: discrete, rate_hz: 1000}
