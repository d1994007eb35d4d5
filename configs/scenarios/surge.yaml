# Anam et al. 2015, surge: 20 N forward on each stern thruster, pitch PID on.
name: surge
description: Forward at 0.92 m/s (2 x 20 N), pitch held by the PID (Anam et al. 2015)
vehicle: ../vehicles/anam2015.yaml
controller: ../controllers/anam2015_pitch_pid.yaml
duration_s: 50.0
step_s: 0.004
sensor_noise: false
setpoints:
  surge_thrust_N: 20.0 # per stern thruster: 2 x 20 N = X_u|u| u^2 gives u = 0.92 m/s
reference:
  u_final_mps: 0.92
  x_final_m: 47.0
  pitch_max_deg: 12.0
