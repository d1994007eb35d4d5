# Anam et al. 2015, heave: descend with 5 N down on each vertical thruster, pitch PID on.
name: heave
description: Descend at 0.25 m/s (2 x 5 N), pitch held by the PID (Anam et al. 2015)
vehicle: ../vehicles/anam2015.yaml
controller: ../controllers/anam2015_pitch_pid.yaml
duration_s: 50.0
step_s: 0.004
sensor_noise: false
setpoints:
  heave_thrust_N: 5.0  # per vertical thruster: 2 x 5 N = Z_w|w| w^2 gives w = 0.25 m/s
reference:             # what the paper reports (Sec. 4), for side-by-side reports
  w_final_mps: 0.25
  z_final_m: 12.5
  pitch_min_deg: -1.8
