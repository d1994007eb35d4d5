# ArduSub's VECTORED_6DOF frame (FRAME_CONFIG 2, libraries/AP_Motors/AP_Motors6DOF.cpp)
# driving configs/vehicles/bluerov2_heavy.yaml, whose thrusters are in PX4's order and
# directions. SERVO n carries ArduSub's Motor n (SERVOn_FUNCTION 33+n-1). ArduSub's factor
# signs fold in each propeller's handedness, so where its motor's (forward, lateral, yaw,
# roll, pitch, throttle) factors are the negative of our thruster's geometry, the channel
# is reversed. tests/test_channel_maps.py checks every row against the allocation matrix.
channel_map:
  - {channel: 1, thruster: motor1_bow_starboard_horizontal, reversed: true}   # fwd -1, lat +1, yaw +1
  - {channel: 2, thruster: motor2_bow_port_horizontal, reversed: true}        # fwd -1, lat -1, yaw -1
  - {channel: 3, thruster: motor3_stern_starboard_horizontal}                 # fwd +1, lat +1, yaw -1
  - {channel: 4, thruster: motor4_stern_port_horizontal}                      # fwd +1, lat -1, yaw +1
  - {channel: 5, thruster: motor5_bow_starboard_vertical, reversed: true}     # roll +1, pitch -1, throttle -1
  - {channel: 6, thruster: motor6_bow_port_vertical}                          # roll -1, pitch -1, throttle -1
  - {channel: 7, thruster: motor7_stern_starboard_vertical}                   # roll +1, pitch +1, throttle -1
  - {channel: 8, thruster: motor8_stern_port_vertical, reversed: true}        # roll -1, pitch +1, throttle -1
