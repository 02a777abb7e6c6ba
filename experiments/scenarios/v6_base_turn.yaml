name: v6_base_turn
description: >-
  Thesis 2.3.2 test 3. +1 N*m right wheel, -1 N*m left wheel, heading pi/4:
  the base turns in place, its turn rate rising to a terminal value set by Cw.
model: base
initial:
  positions: {base_angular: 0.7853981633974483}
controller:
  kind: none
  open_loop_torques: {tau_r: 1.0, tau_l: -1.0}
timing: {duration: 10.0, control: discrete, rate_hz: 1000}
