# Gates for a lockstep loopback run in CI: nothing lost, nothing malformed, the loop kept
# its answers, the pitch stayed close. Timing gates belong to real-time runs.
lost_frames: 0
bad_frames: 0
failsafe_events: 0
pitch_rms_deg: 8.0
truncated: false
