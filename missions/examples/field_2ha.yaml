# The 2 ha test field of tests/companion/test_field_coverage.py: an irregular plot of about
# 170 m x 130 m with a pond and a barn as holes (no-fly, no-spray).  The planner picks the
# lane heading with the fewest turns; the flight takes about 87 min of mission time, so it is
# flown by command (docs/fields.md), not in CI, where only its plan is tested.
schema_version: 1
name: field_2ha
description: 2 ha irregular field with two holes, 3 vehicles, spraying, no wind.

field:
  boundary_enu_m: [[0, 0], [165, -8], [172, 60], [150, 128], [20, 122], [-6, 64]]
  holes_enu_m:
    - [[60, 50], [80, 46], [86, 62], [70, 72], [56, 64]]     # pond
    - [[120, 20], [132, 20], [132, 30], [120, 30]]           # barn
  working_height_m: 2.0
  swath_width_m: 1.6
  lane_overlap_m: 0.3

vehicles:
  - {id: uav1, role: leader,   start_enu_m: [2.0, 3.0, 0.0]}
  - {id: uav2, role: follower, start_enu_m: [1.0, 2.0, 0.0]}
  - {id: uav3, role: follower, start_enu_m: [1.0, 4.0, 0.0]}

formation:
  offsets_enu_m:
    uav1: [0, 0, 0]
    uav2: [0, -1, 0]
    uav3: [0, 1, 0]
  receive_from:
    uav2: {uav1: 1.0}
    uav3: {uav2: 1.0}

guidance:
  cruise_speed_m_s: 1.5

control:
  max_tilt_deg: 14.0

spray:
  command: do_set_actuator
  actuator: 1

sim:
  duration_limit_s: 6000.0
