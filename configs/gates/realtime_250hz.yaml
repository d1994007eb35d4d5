# Gates for a real-time run at 250 Hz against a board (what a team's CI may ask).
round_trip_p99_ms: 5
missed_deadline_ratio: 0.005
lost_frames: 0
lateness_p99_ms: 1.0
command_rate_min_hz: 200
pitch_rms_deg: 3.0
