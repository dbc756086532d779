# copter_obstacles (issue 16): copter_square's fleet, formation and limits flying east at 5 m/s
# through three rectangles, one a pop-up the 30 m sensor finds in flight.  Scaled from
# paper_obstacles_short for copters: buffer 1 m (criterion: clearance >= the buffer), separation
# >= 1.5 m.  Real ArduCopter SITL with default parameters failed this kind of scene (separation
# 0.15 m, the GUIDED shaping lagged 0.7 s); the bring-up now sets the parameters it needs
# (onboard/autopilot/bringup_params.py, docs/sitl.md).
name: copter_obstacles
description: copter_square's fleet through three rectangles, one a pop-up (issue 16)
duration_s: 75.0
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
obstacles:
  - {id: A, rectangle_m: [120.0, 0.0, 135.0, 12.0]}
  - {id: B, rectangle_m: [190.0, -14.0, 202.0, -3.0]}
  - {id: C, rectangle_m: [255.0, -4.0, 265.0, 6.0], popup: true}
danger:
  buffer_m: 1.0
  planner: gnn
  sensor_range_m: 30.0
  lookahead_m: 45.0
  corridor_half_width_m: 2.0
  path_margin_m: 1.5
  target_beyond_m: 25.0
  clear_hold_s: 1.0
  regroup_clearance_m: 8.0
  lane_spacing_m: 2.5
  guidance_lookahead_m: 12.0
  separation_min_m: 3.0
  collision_distance_m: 4.0
  collision_horizon_s: 5.0
  keepout_length_m: 8.0
  keepout_width_m: 4.0
  keepout_margin_m: 1.0
safety: {separation_min_m: 2.0}
criteria: {form_by_s: 20.0, obstacle_clearance_min_m: 1.0, separation_min_m: 1.5}
runner:
  airframe: multicopter
  personality: px4
  start: ground
  altitude_m: 10.0
  record_from_s: 3.0
