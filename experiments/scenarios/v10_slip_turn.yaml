name: v10_slip_turn
description: >-
  Beside the thesis's nine: turn in place on a slipping base (base_model slip,
  thesis future work 2). Whole robot, arm hanging (loads equal front and
  rear), +4 / -4 N*m on the wheels, 1.24 times the breakaway torque
  mu m g (wheelbase/2) R / L = 3.22 N*m: the base breaks away and turns in
  place at the rate where the drive moment equals the Coulomb moment of the
  four wheels plus Cw omega. The thesis's +1 / -1 N*m of test 6 only creeps.
model: mobile_manipulator
base_model: slip
params: {base.slip_longitudinal: false}  # the rolling wheels' closed forms (spinning wheels: tests/sim/test_slip_wheels.py)
initial:
  positions: {waist: 0.0, shoulder: -1.5707963267948966, elbow: 0.0}
controller:
  kind: none
  open_loop_torques: {tau_r: 4.0, tau_l: -4.0}
timing: {duration: 10.0, control: discrete, rate_hz: 1000}
