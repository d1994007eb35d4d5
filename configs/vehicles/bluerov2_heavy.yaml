# Blue Robotics BlueROV2 Heavy: the vehicle most PX4 and ArduSub users fly.
# Hydrodynamics: von Benzon, Sorensen, Uth, Ouerghi, Zhang, Nielsen, "An open-source
# benchmark simulator: control of a BlueROV2 underwater robot", J. Mar. Sci. Eng.
# 10(12), 2022, Table A1 (their magnitudes, written here in SNAME form, i.e. negative).
# Thruster ORDER and DIRECTIONS follow PX4's airframe 60002_uuv_bluerov2_heavy
# (CA_AIRFRAME 7, CA_ROTOR0..7 AX/AY/AZ; PWM_MAIN_FUNC1..8 = Motor1..8), so that
# HIL_ACTUATOR_CONTROLS.controls[i] from a PX4 board drives thruster i here.
# PX4's CA_ROTORn_PX/PY/PZ are normalised (+-0.5, +-0.3, 0.2); the metric positions
# are von Benzon's. ArduSub numbers its VECTORED_6DOF motors differently: its
# profile maps SERVO_OUTPUT_RAW channels to these thrusters in configs (see README).
name: bluerov2_heavy
description: BlueROV2 Heavy (8 thrusters, vectored), von Benzon et al. 2022 parameters, PX4 thruster order
source: von Benzon et al. 2022 Table A1; PX4 airframe 60002_uuv_bluerov2_heavy

environment:
  water_density_kg_m3: 1000.0   # von Benzon et al. model fresh water (a test tank)
  gravity_m_s2: 9.81

mass_kg: 13.5
displaced_volume_m3: 0.0134     # B = 131.5 N against W = 132.4 N: the published set is 0.9 N heavy
center_of_gravity_m: [0.0, 0.0, 0.0]
center_of_buoyancy_m: [0.0, 0.0, -0.01]   # CB 10 mm above CG: statically stable in roll and pitch
inertia_about_origin_kg_m2: [0.26, 0.23, 0.37]

added_mass:        # von Benzon et al. 2022, Table A1 (identified, diagonal)
  X_udot: -6.36
  Y_vdot: -7.12
  Z_wdot: -18.68
  K_pdot: -0.189
  M_qdot: -0.135
  N_rdot: -0.222

linear_damping:    # Table A1; the others are 0 there
  X_u: -13.7
  Z_w: -33.0
  M_q: -0.8

quadratic_damping: # Table A1
  X_u|u|: -141.0
  Y_v|v|: -217.0
  Z_w|w|: -190.0
  K_p|p|: -1.19
  M_q|q|: -0.47
  N_r|r|: -1.5

# T200 thrust against normalised input V in [-1, 1] (von Benzon et al. 2022, eq. for the
# 16 V thruster curve fit): F = -140.3 V^9 + 389.9 V^7 - 404.1 V^5 + 176.0 V^3 + 8.9 V, ~30 N at V = 1.
# Horizontal thrusters vectored at 45 deg, at (+-0.156, +-0.111, 0.085) m; vertical at (+-0.12, +-0.218, 0) m.
thrusters:
  - {name: motor1_bow_starboard_horizontal, position_m: [0.156, 0.111, 0.085], direction: [0.70710678, -0.70710678, 0.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "PX4 CA_ROTOR0 AX 1 AY -1"}
  - {name: motor2_bow_port_horizontal, position_m: [0.156, -0.111, 0.085], direction: [0.70710678, 0.70710678, 0.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR1 AX 1 AY 1"}
  - {name: motor3_stern_starboard_horizontal, position_m: [-0.156, 0.111, 0.085], direction: [0.70710678, 0.70710678, 0.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR2 AX 1 AY 1"}
  - {name: motor4_stern_port_horizontal, position_m: [-0.156, -0.111, 0.085], direction: [0.70710678, -0.70710678, 0.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR3 AX 1 AY -1"}
  - {name: motor5_bow_starboard_vertical, position_m: [0.12, 0.218, 0.0], direction: [0.0, 0.0, -1.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR4 AZ -1"}
  - {name: motor6_bow_port_vertical, position_m: [0.12, -0.218, 0.0], direction: [0.0, 0.0, 1.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR5 AZ 1"}
  - {name: motor7_stern_starboard_vertical, position_m: [-0.12, 0.218, 0.0], direction: [0.0, 0.0, 1.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR6 AZ 1"}
  - {name: motor8_stern_port_vertical, position_m: [-0.12, -0.218, 0.0], direction: [0.0, 0.0, -1.0],
     model: polynomial, max_forward_thrust_N: 30.4, max_reverse_thrust_N: 30.4, time_constant_s: 0.05,
     polynomial_terms: [[9, -140.3], [7, 389.9], [5, -404.1], [3, 176.0], [1, 8.9]], note: "CA_ROTOR7 AZ -1 (PX4 default)"}

sensors:
  seed: 2
