# Paper Section IV-A/C (Fig. 8, 10, 11): the 4-UAV square meets three known
# obstacles and one pop-up obstacle (unknown until a UAV's sensor reaches it,
# 200 m: the paper's obstacle at x = 800 m is seen after x = 600 m), switches
# to danger mode, breaks formation, flies around them and regroups.
# Frame: local ENU (x east, y north), metres and seconds.
name: paper_obstacles
description: 4 UAVs in a 20 m square avoid 3 known obstacles and 1 pop-up obstacle, then regroup
duration_s: 170.0
vehicles:
  - {id: 1, position_m: [0.0, 60.0], velocity_m_s: [25.0, 0.0]}
  - {id: 2, position_m: [-40.0, -20.0], velocity_m_s: [25.0, 0.0]}
  - {id: 3, position_m: [30.0, -70.0], velocity_m_s: [25.0, 0.0]}
  - {id: 4, position_m: [-70.0, 20.0], velocity_m_s: [25.0, 0.0]}
formation: {shape: square, spacing_m: 20.0, course_deg: 90.0, speed_m_s: 25.0}
limits: {speed_min_m_s: 17.9, speed_max_m_s: 35.7, accel_max_m_s2: 4.9}
controller:
  dt_s: 0.1
  mpc: {horizon_steps: 20}
obstacles:
  - {id: A, rectangle_m: [1500.0, -40.0, 1600.0, 30.0]}
  - {id: B, rectangle_m: [1750.0, 60.0, 1850.0, 160.0]}
  - {id: C, rectangle_m: [1800.0, -170.0, 1900.0, -70.0]}
  - {id: D, rectangle_m: [2150.0, -60.0, 2230.0, 20.0], popup: true}
danger:
  buffer_m: 4.0
  planner: gnn
  sensor_range_m: 200.0
  lookahead_m: 400.0
criteria:
  form_by_s: 45.0
  regroup_by_s: 150.0
  rms_formation_error_max_m: 0.5
  obstacle_clearance_min_m: 4.0
  separation_min_m: 8.0
