name: copter_square
description: 4 multicopters form a 5 m square heading east at 5 m/s (paper Sec. IV-B scaled for copters)
duration_s: 40.0
vehicles:
  - {id: 1, position_m: [0.0, 15.0], velocity_m_s: [1.0, 0.0]}
  - {id: 2, position_m: [-10.0, -5.0], velocity_m_s: [1.0, 0.0]}
  - {id: 3, position_m: [7.5, -17.5], velocity_m_s: [1.0, 0.0]}
  - {id: 4, position_m: [-17.5, 5.0], velocity_m_s: [1.0, 0.0]}
formation: {shape: square, spacing_m: 5.0, course_deg: 90.0, speed_m_s: 5.0}
limits: {speed_min_m_s: 0.5, speed_max_m_s: 8.0, accel_max_m_s2: 2.5}
controller:
  dt_s: 0.1
  safe_mode: {q_position: 0.01, q_velocity: 0.05, q_reference_velocity: 0.05, r_relative: 1.0, r_reference: 1.0}
  mpc: {horizon_steps: 20}
safety: {separation_min_m: 2.0}  # the 5 m square: slots 5 m apart
criteria: {form_by_s: 20.0, rms_formation_error_max_m: 0.4, separation_min_m: 1.5}
runner:
  airframe: multicopter
  personality: px4
  start: ground
  altitude_m: 10.0
  record_from_s: 3.0
