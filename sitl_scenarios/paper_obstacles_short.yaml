# paper_obstacles (Paper Sec. IV-A/C, Fig. 8/10/11) shortened to 68 s of flight for the
# real-time tests (tests/test_runner_obstacles.py flies it with `uavf run`,
# tests/test_process_integration.py its first 51 s over the processes): the four
# UAVs start near their square slots, form, meet one known obstacle (the paper's A,
# moved to x = 550 m: danger mode, formation broken), detect one pop-up obstacle
# (the paper's D, x = 850 m, unknown until a UAV's 200 m sensor reaches it) and regroup.
# uavf sim: formed 7.5 s, regrouped 50.3 s, closest approach 10.0 m, separation 11.1 m.
name: paper_obstacles_short
description: paper_obstacles (Sec. IV-A/C) shortened to 68 s - square slots, known A, pop-up D
duration_s: 68.0
vehicles:
  - {id: 1, position_m: [14.0, 13.0], velocity_m_s: [25.0, 0.0]}
  - {id: 2, position_m: [6.0, -14.0], velocity_m_s: [25.0, 0.0]}
  - {id: 3, position_m: [-14.0, -7.0], velocity_m_s: [25.0, 0.0]}
  - {id: 4, position_m: [-7.0, 14.0], velocity_m_s: [25.0, 0.0]}
formation: {shape: square, spacing_m: 20.0, course_deg: 90.0, speed_m_s: 25.0}
limits: {speed_min_m_s: 17.9, speed_max_m_s: 35.7, accel_max_m_s2: 4.9}
controller:
  dt_s: 0.1
  mpc: {horizon_steps: 20}
  safe_mode: {q_position: 0.02, q_velocity: 0.1}
obstacles:
  - {id: A, rectangle_m: [550.0, 0.0, 620.0, 60.0]}
  - {id: D, rectangle_m: [850.0, -40.0, 900.0, 0.0], popup: true}
danger:
  buffer_m: 4.0
  planner: gnn
  sensor_range_m: 200.0
  lookahead_m: 250.0
  clear_hold_s: 1.0
  regroup_clearance_m: 40.0
criteria:
  form_by_s: 15.0
  regroup_by_s: 66.0
  obstacle_clearance_min_m: 4.0
  separation_min_m: 8.0
