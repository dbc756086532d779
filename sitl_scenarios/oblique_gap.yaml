# Issue 11 item 2: an oblique, off-centre narrow gap.  Two 1200 m long, 20 m thick walls on one line at
# 45 deg to the course (east) leave an 80 m gap (along the wall line) centred 150 m north of the course
# line at x = 1800 m.  Lanes 0-2 pass through the gap (lane 2's corridor admits its fillets only at about
# 21 m/s), lane 3 (46 m margin each side) is closed and joins the single file on lane 0.  With the
# fly-over guidance a UAV reached wall_a's corner (0.00 m); with the fillet guidance (docs/danger_mode.md,
# "Curvature-limited guidance") no UAV comes within 10 m of a wall.
name: oblique_gap
description: "4 UAVs in a 20 m square pass an 80 m gap between two long walls at 45 deg to the course, 150 m off the course line"
duration_s: 200.0
vehicles:
  - {id: 1, position_m: [0.0, 60.0], velocity_m_s: [25.0, 0.0]}
  - {id: 2, position_m: [-40.0, -20.0], velocity_m_s: [25.0, 0.0]}
  - {id: 3, position_m: [30.0, -70.0], velocity_m_s: [25.0, 0.0]}
  - {id: 4, position_m: [-70.0, 20.0], velocity_m_s: [25.0, 0.0]}
formation: {shape: square, spacing_m: 20.0, course_deg: 90.0, speed_m_s: 25.0}
limits: {speed_min_m_s: 17.9, speed_max_m_s: 35.7, accel_max_m_s2: 4.9}
obstacles:
  - {id: wall_a, polygon_m: [[1835.4, 171.2], [2683.9, 1019.7], [2669.7, 1033.9], [1821.2, 185.4]]}
  - {id: wall_b, polygon_m: [[930.3, -733.9], [1778.8, 114.6], [1764.6, 128.8], [916.1, -719.7]]}
danger:
  buffer_m: 4.0
criteria:
  obstacle_clearance_min_m: 4.0
  separation_min_m: 8.0
