# Robot numbers: the one source of truth (SI units, radians).
# Values from the thesis's annex A are marked "annex A.x"; every value the
# thesis leaves out carries the reason for the number chosen.

gravity: 9.81                    # m/s^2 along -z (thesis 2.2.1)

arm:
  # Katana 6M-180, three joints used (thesis table 2.1 / annex A.1).
  # Links are thin uniform rods: COM at mid-length, inertia m*l^2/12 across
  # the rod and zero along it.
  d1: 0.06                       # m, waist link length along the waist axis (annex A.1)
  a2: 0.19                       # m, shoulder link length (annex A.1)
  a3: 0.327                      # m, elbow link length (annex A.1)
  m1: 2.867                      # kg, waist link (annex A.1)
  m2: 0.633                      # kg, shoulder link (annex A.1)
  m3: 1.300                      # kg, elbow link (annex A.1)
  friction: [0.42, 0.42, 0.42]   # N*m*s/rad, viscous, waist/shoulder/elbow (annex A.1)
  # Rotor inertia added on the diagonal of M. The rod model gives the waist
  # zero inertia about its own axis, so M(1,1) = 0 whenever the arm is
  # vertical; 1e-3 kg*m^2 (order of a geared DC motor's reflected rotor
  # inertia) keeps M invertible there. Shoulder and elbow stay the thesis's.
  armature: [1.0e-3, 0.0, 0.0]   # kg*m^2
  # Centre of mass of each link along it, as a fraction of its length from its
  # joint (waist along d1, shoulder along a2, elbow along a3): 0.5 = the thesis's
  # uniform rods (annex A.1: s1 = -d1/2, s2 = -a2/2, s3 = -a3/2). The inertia
  # about the COM stays m*l^2/12; studies of model error move the COM here.
  com_fraction: [0.5, 0.5, 0.5]
  # Encoder counts per joint revolution (Katana 300 config katana6M180.cfg,
  # motors 1-3; see shared hardware fact sheet).
  encoder_counts: [51200, 94976, 81408]
  # Joint limits of the real arm from the same config (rad, project angles):
  # (min, max) per joint, the motors' valid angle ranges (waist +-173.35 deg,
  # shoulder -18.75..124.25 deg, elbow -127.3..122.7 deg). The simulator does
  # not enforce them on the motion (the thesis's tests let the arm hang at
  # -90 deg); scenarios refuse reference targets outside them, and the
  # hardware backend clips its commands to them.
  joint_limits: [[-3.025528, 3.025528], [-0.327249, 2.168571], [-2.221804, 2.141518]]
  mount: [0.0, 0.0, 0.277]       # m, waist origin in the base frame: centre of the Pioneer 3-AT top plate (height 0.277 m); the thesis puts the arm on the base axis
  visual_radius: 0.03            # m, drawn rod radius (rendering only)
  # Inertia of each link about its own axis, m*r^2/2 for a rod of radius r;
  # the across-axis terms stay m*l^2/12 whatever r. 0 is the thesis's thin rod.
  rod_radius: 0.0                # m
  # Other engines (MuJoCo, Gazebo) refuse a zero principal inertia. Their
  # exports use this radius: the smallest change that makes every link's
  # inertia positive definite (the triangle inequality holds for any r up to
  # l/sqrt(3)); 1 mm adds 0.3-1.4e-6 kg*m^2 about the rod axes, which the nine
  # verification tests never excite (tests/test_crosscheck_mujoco.py).
  interop_rod_radius: 0.001      # m
  # Peak joint torques (N*m), where the simulator saturates when asked
  # (controller.torque_limits). Not in the thesis. Estimate, motor side x
  # gearing: torque = k_M x I_max x N x eta with the Faulhaber 2342-012CR
  # DC motors of Katana 6M joints 1-3 (k_M ~ 13.4 mN*m/A, Faulhaber data
  # sheet), I_max ~ 3 A (the Katana motor boards' current limit as we
  # understand the Katana 6M-180 technical description; not verified),
  # N = the joint's total reduction read from the encoder counts above
  # (512 motor counts per motor revolution: 51200/512 = 100, 94976/512 =
  # 185.5, 81408/512 = 159) and eta ~ 0.75 (harmonic drive). This gives
  # 3.0, 5.6 and 4.8 N*m. Uncertain by perhaps a factor of 2 either way:
  # the datasheet we cite from memory gives no joint torques. Check that
  # passes: the shoulder limit exceeds the 5.1 N*m that holds the thesis's
  # arm stretched out horizontally (m2 g a2/2 + m3 g (a2 + a3/2)).
  torque_limits: [3.0, 5.6, 4.8]
  # Joint speed limits (rad/s), for the exports (URDF <limit velocity>); the
  # simulator does not enforce them. The Katana's speed limit is one byte of
  # encoder counts per 10 ms, and the ROS katana driver takes 180 as the
  # largest it sends (shared hardware fact sheet): 180 * 100 / counts * 2 pi
  # with the encoder counts above.
  velocity_limits: [2.208932, 1.190799, 1.389266]
  # Motor encoder counts per motor revolution (512, see torque_limits): the
  # joints' gear reductions are encoder_counts / 512 = 100, 185.5 and 159.
  # The exports carry them in each joint's <transmission> (the armature above
  # is the rotor inertia reflected through them).
  motor_encoder_counts: 512
  # Rate at which the arm's positions are read on the robot (Hz). The
  # thesis gives none; the Katana's serial link (57600 baud, one position
  # query per motor, ~6 bytes each way) allows about 100 joint readings a second.
  sensor_rate_hz: 100.0

base:
  # Pioneer 3-AT (annex A.3 for mass, track and wheel radii).
  mass: 12.0                     # kg (annex A.3)
  track: 0.381                   # m, wheel centre to wheel centre, L (annex A.3)
  wheel_radius_right: 0.111      # m, Rr (annex A.3)
  wheel_radius_left: 0.111       # m, Rl (annex A.3)
  # Not given by the thesis: yaw inertia of a uniform 12 kg box of the
  # Pioneer 3-AT's footprint, m*(l^2+w^2)/12.
  length: 0.508                  # m, chassis footprint length (Pioneer 3-AT)
  width: 0.497                   # m, chassis footprint width (Pioneer 3-AT)
  yaw_inertia: 0.505073          # kg*m^2, Jb = 12*(0.508^2+0.497^2)/12
  # Not given by the thesis: chosen so the open-loop tests of 2.3.2 reach a
  # terminal speed in a few seconds near the real robot's top speeds.
  # Cv: time constant mb/Cv = 1 s, 1+1 N*m gives 9.01 N -> 0.75 m/s terminal.
  linear_friction: 12.0          # N*s/m, Cv
  # Cw: time constant Jb/Cw = 0.36 s, +1/-1 N*m gives 3.43 N*m -> 2.45 rad/s
  # terminal (the Pioneer 3-AT turns at up to ~140 deg/s).
  angular_friction: 1.4          # N*m*s/rad, Cw
  # Wheel encoder counts per wheel revolution. Not in the thesis nor the
  # fact sheets: 100-line quadrature encoder behind a 49.8:1 gearbox.
  encoder_counts: 19920
  # Drawing only (the dynamics use mass, Jb, track and radii).
  chassis_height: 0.18           # m
  chassis_bottom: 0.097          # m, so the top plate sits at 0.277 m
  wheelbase: 0.268               # m, front to rear axle (Pioneer 3-AT); also the slip model's contact points
  wheel_width: 0.095             # m

  # Which base dynamics a run uses (a Scenario's base_model overrides it):
  #   no_slip  the thesis's unicycle: the no-side-slip constraint is exact (default);
  #   slip     skid-steer with lateral tyre sliding (see robot/model/slip_base.py);
  #            with slip_longitudinal: true also wheel spin (robot/model/slip_wheels.py).
  model: no_slip
  # Slip model (Kozlowski and Pazderski 2004's skid-steer dynamics): four
  # wheel contact points on the ground at (+-wheelbase/2, +-track/2) in the
  # base frame (Pioneer 3-AT wheelbase 0.268 m, track 0.381 m above); unless
  # slip_longitudinal is on, the wheels roll (the thesis's B matrix gives the
  # traction, Cv and Cw the drive-train and rolling losses, as in the no-slip
  # model), and slide sideways against Coulomb friction regularised as
  #   F_lat = -mu * N_i * tanh(v_lat / v_eps),
  # with N_i the static wheel loads of the whole robot (arm included) at the
  # run's initial pose.
  # mu: rubber tyre sliding on a dry, hard indoor floor, low end of the usual
  # 0.5-0.8 range for rubber on concrete (not measured on this robot). The
  # measurement that sets it: the smallest opposite wheel torque tau* at which
  # the robot starts to turn in place, mu = tau* * L / (R * m * g * wheelbase/2)
  # (3.22 N*m per wheel for the whole robot at mu = 0.5; check v10). With
  # spinning wheels the friction circle gives tau* = mu m g R / sqrt((L/a)^2 + 4),
  # 2.63 N*m (a = wheelbase/2), so mu = tau* sqrt((L/a)^2 + 4) / (m g R).
  tyre_friction: 0.5             # mu (dimensionless)
  # v_eps: the regularisation speed. Set by the integrator: the lateral
  # sliding mode's time constant is v_eps/(mu*g) = 2 ms, twice the 1 kHz
  # period, so classic RK4 (stable for h*|lambda| < 2.78) resolves it at one
  # step per period (h*|lambda| ~ 0.5 laterally, ~ 0.7 in yaw); below tau* the
  # base creeps at wheel slip speeds v_eps * atanh(tau/tau*).
  slip_speed: 0.01               # m/s
  # Longitudinal slip (an option of the slip model; off: the wheels roll).
  # On, each side's wheels get a spin state driven by the side's motor
  # torque, and every contact slides in both directions against the same
  # regularised Coulomb law applied to its slip velocity vector (friction
  # circle, isotropic): F_i = -mu N_i tanh(|s_i|/v_eps) s_i/|s_i|, with
  # s_i = (vx - wz y_i - R w_side, vy + wz x_i). The contacts then carry the
  # physical traction: straight ahead (tau_r + tau_l)/R, twice the thesis's
  # B row (eq. 2.8's half); the yaw row is the thesis's. Controllers keep
  # the thesis's model. Cv and Cw stay on the chassis as in the other models.
  slip_longitudinal: false
  # Spin inertia of one side's drive (kg*m^2, at the wheel axle): two wheels
  # and two motors behind their 49.8:1 gearheads. Not measured; estimated:
  # wheel and tyre about 0.6 kg as an annulus from 0.06 m to R = 0.111 m,
  # m (r1^2 + r2^2)/2 = 0.0048 kg*m^2; a 40 mm-class 12 V brushed motor's
  # rotor about 5e-6 kg*m^2 (catalogue order for that frame size), reflected
  # through the gearhead 5e-6 * 49.8^2 = 0.0124 kg*m^2; per side
  # 2 * (0.0048 + 0.0124) = 0.034. It adds 2 J/R^2 = 5.6 kg of equivalent
  # mass straight ahead. The measurement that sets it: a lifted side's
  # wheels spun up by a known torque, J = tau / w_dot. Stiffness: the wheel-slip modes decay at about
  # (mu/v_eps)(g + R^2 N_side/J), 1.6e3 1/s for the base alone and 2.2e3 1/s
  # (Jacobian) for the whole robot with the arm hanging, h|lambda| = 2.18 at
  # 1 kHz; the discrete loop's RK4 (stable below 2.785) takes as many
  # sub-steps as keep h|lambda| <= 2.2 at the initial state (1 here, 2 with
  # the arm stretched sideways; sim.build.plant_substeps), the continuous
  # loops are implicit in them.
  wheel_inertia: 0.034           # kg*m^2 per side
  # Peak torque of one side's wheels, tau_r or tau_l (N*m). Not in the
  # thesis. Sources: the robot's rated traction (Pioneer 3-AT operations
  # manual: climbs a 35 % grade), the loaded mass (base.mass 12 kg, annex
  # A.3, plus the arm's m1 + m2 + m3 = 4.8 kg, annex A.1: 16.8 kg) and the
  # model's input matrix (thesis eq. 2.8/2.15: force = tau_r/(2R) + tau_l/(2R),
  # so both sides at the limit T give T/R). Traction needed on the grade:
  # 16.8 x 9.81 x sin(atan 0.35) = 54.4 N, hence T = 54.4 x 0.111 = 6.04 N*m
  # per side. (An earlier value, 2.16 N*m, was sized for 12 kg and read the
  # force as (tau_r + tau_l)/R, twice the model's B: through B it gave only
  # 19.5 N.) The motors could give more at stall (two 12 V motors per side
  # behind a 49.8:1 gearhead); the grade rating is what the maker states
  # reaches the ground. Uncertain by perhaps +-50 %.
  torque_limit: 6.04
  # Exports only (the URDF's four wheel links; the dynamics use the base's
  # mass and Jb above, which include the wheels). Mass of one wheel with its
  # tyre: about 0.6 kg (the estimate behind wheel_inertia); the exports draw
  # each wheel as a solid cylinder of this mass, and the base_link keeps the
  # rest so the whole base's mass, centre of mass and inertia are unchanged.
  wheel_mass: 0.6                # kg per wheel
  # Wheel speed limit (rad/s, URDF <limit velocity> of the wheel joints): the
  # Pioneer 3-AT's rated top speed, 0.7 m/s (as we recall its spec sheet; not
  # verified), over the wheel radius 0.111 m.
  wheel_velocity_limit: 6.306306
  # The robot reports its state (ARCOS server information packets) every
  # 100 ms, wheel speeds as whole mm/s (Pioneer operations manual).
  report_rate_hz: 10.0
  velocity_resolution: 0.001     # m/s per wheel
