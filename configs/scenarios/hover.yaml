# Anam et al. 2015, hover: zero set-points, pitch PID holding 0 deg for 50 s.
name: hover
description: Hover in place, pitch PID on, no surge or heave thrust (Anam et al. 2015)
vehicle: ../vehicles/anam2015.yaml
controller: ../controllers/anam2015_pitch_pid.yaml
duration_s: 50.0
step_s: 0.004          # 250 Hz, the rate the bench runs at
sensor_noise: false    # the paper's figures were made with ideal sensors
setpoints: {}
reference:
  pitch_max_deg: 0.016  # the paper: max 16e-3 deg
  x_final_m: 0.033      # 0.033 m drift in 50 s
