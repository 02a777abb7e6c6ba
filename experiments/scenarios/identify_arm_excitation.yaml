name: identify_arm_excitation
description: 'Optimal excitation for identification (experiments/identification/excitation.py):
  a 5-harmonic Fourier series per joint, period 10 s, regressor condition number 1.77;
  arm CTP tracks it at 1 kHz with 3-count encoders.'
model: arm
controller:
  kind: ctp_decoupled
  gains:
    waist:
      kp: 100.0
      kd: 20.0
    shoulder:
      kp: 100.0
      kd: 20.0
    elbow:
      kp: 100.0
      kd: 20.0
initial:
  positions:
    waist: 0.0
    shoulder: 0.9
    elbow: -0.6
reference:
  waist:
    kind: fourier
    t0: 1.0
    period: 10.0
    sine:
    - 0.618364
    - -0.290812
    - -0.007573
    - -0.049472
    - 0.036773
    cosine:
    - -0.90653
    - 0.19895
    - 0.104119
    - -0.076868
    - 0.016142
  shoulder:
    kind: fourier
    t0: 1.0
    period: 10.0
    sine:
    - -0.035516
    - -0.01711
    - 0.001005
    - 0.000361
    - 0.013055
    cosine:
    - 0.507221
    - 0.144118
    - 0.060093
    - 0.030975
    - -0.084805
  elbow:
    kind: fourier
    t0: 1.0
    period: 10.0
    sine:
    - 0.2463
    - 0.207326
    - 0.011491
    - -0.07858
    - -0.076221
    cosine:
    - -0.724747
    - -0.112615
    - 0.045931
    - -0.029517
    - 0.049364
sensor:
  kind: encoder
  noise_counts: 3
  seed: 7
timing:
  duration: 30.0
  control: discrete
  rate_hz: 1000.0
