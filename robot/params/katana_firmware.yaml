# The Katana 300's own position controller, as the emulator's "firmware" arm servo runs it
# (robot/hardware/firmware.py). The controller's gains and limits per motor are the KNI
# configuration file's (configfiles300/katana6M180.cfg: kspeed_nmp, kpos_nmp, kI_nmp,
# maxppwm_nmp / maxnpwm_nmp, maxpspeed_nmp, maxaccel_nmp; robot/hardware/katana_protocol.py,
# katana300_6m180) and can be changed by the host with S 1 / S 2 / S 3 / S 4. What the public
# sources do not give - how the firmware scales those bytes, its loop period, the motor's
# electrical constants - is below, each an estimate with its evidence. docs/chapter4.md gives
# the chapter-4 cells' sensitivity to each (the cells at 0.5x and 2x the estimate).

# s, the slave boards' control tick. Estimate: every rate the controller speaks in is per 10 ms
# (speed limits in counts/10 ms, acceleration in counts/(10 ms)^2, the D reply's velocity, the
# spline segments' time unit), so the profile and the loop are taken to run on that tick.
tick: 0.01

# PWM byte of full duty: "0 -> 0 %, 70 -> 100 % of the supply" (KNI's TMotSCP comment; published).
pwm_full_scale: 70

# Position compensator: speed command (counts per tick) = kpos * (setpoint - position) (counts)
# / position_scale. Estimate 16. Evidence: the loop is a plain cascade (position compensator
# feeding a speed compensator, no speed feed-forward named anywhere), so a motor running at its
# speed limit trails its setpoint by v * position_scale / kpos counts, and that lag must stay
# under the crash limit (800 counts, the same file) at the speeds KNI's users set with crash limits
# on: the file's 30 counts/10 ms and the ROS Katana-300 driver's 60 give 240 and 480 counts at 16
# (32 would trip the crash limit at 60 counts/10 ms). With kpos 2 the position loop's rate is
# kpos / (position_scale * tick) = 12.5 1/s.
position_scale: 16.0

# Speed compensator: PWM = kspeed * (speed command - measured speed) (counts per tick) /
# speed_scale, plus the integral term. Estimate 64. Evidence: the speed loop's gain is
# kspeed / speed_scale times the motor's speed per PWM unit (about 10.4 counts per tick at full
# supply, whatever the gear: V / (k_E * 2 pi) * 512 counts * tick / 70); a 10 ms loop with one
# tick of measurement delay on the elbow (electrical time constant J R / (N^2 k_M k_E) about
# 26 ms) holds a loop gain of a few: kspeed 15 / 64 * 10.4 = 2.4 (elbow, waist), 7 / 64 * 10.4 =
# 1.1 (shoulder). At 16 the elbow's speed loop chatters at the PWM limit.
speed_scale: 64.0

# Integral term: "the control output divided by kI added to the final output" (KNI's TMotSCP
# comment; published): PWM = u + (sum of u over the ticks) / kI. The sum is clamped so that its
# share alone cannot exceed the PWM limit (anti-windup; an assumption: older firmware lists kARW
# "not yet active").

# Motor and drive (Faulhaber 2342-012CR on Katana 6M joints 1-3, as the torque limits of
# mobile_manipulator.yaml). The joint torque is the current's, i = (duty * supply - k_E N w) / R,
# clipped at current_limit, times the joint's torque limit / current_limit (the limit is
# k_M I_max N eta there); N = encoder counts per joint turn / motor_counts_per_turn.
supply_voltage: 12.0           # V, the motors' nominal winding voltage (012 = 12 V); estimate
terminal_resistance: 1.9       # ohm, Faulhaber 2342S012CR data sheet (as we recall it; not verified)
back_emf_constant: 0.0134      # V*s/rad, = k_M 13.4 mN*m/A (data sheet, as mobile_manipulator.yaml)
current_limit: 3.0             # A, as mobile_manipulator.yaml's torque limits
motor_counts_per_turn: 512     # encoder counts per motor turn (mobile_manipulator.yaml's gear ratios)
