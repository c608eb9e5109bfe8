# Non-convex (L-shaped) field: 20 m x 8 m along the south side plus an 8 m x 12 m strip
# running north on the west side (256 m^2).  Every lane meets this field in one interval, so
# the planner covers it with lanes of different lengths joined without crossing the notch
# (a U opening across the lanes is split into cells: tests/companion/test_field_coverage.py).
# Light Dryden-like turbulence instead of the paper's wind; all other keys take defaults.
schema_version: 1
name: l_field
description: L-shaped (non-convex) field, 3 vehicles, seeded Dryden-like turbulence.

field:
  boundary_enu_m: [[0, 0], [20, 0], [20, 8], [8, 8], [8, 20], [0, 20]]
  working_height_m: 2.5
  swath_width_m: 1.6
  lane_overlap_m: 0.3

vehicles:
  - {id: uav1, role: leader,   start_enu_m: [2.0, 3.0, 0.0]}
  - {id: uav2, role: follower, start_enu_m: [1.0, 1.0, 0.0]}
  - {id: uav3, role: follower, start_enu_m: [1.0, 5.0, 0.0]}

formation:
  offsets_enu_m:
    uav1: [0, 0, 0]
    uav2: [0, -1, 0]
    uav3: [0, 1, 0]
  receive_from:                # both followers hear the leader; uav3 also hears uav2
    uav2: {uav1: 1.0}
    uav3: {uav1: 0.5, uav2: 0.5}

obstacles:
  - {id: pole1, center_enu_m: [14.0, 4.5], radius_m: 0.15, height_m: 6.0, influence_distance_m: 1.5}
  - {id: tree1, center_enu_m: [4.0, 14.0], radius_m: 0.4,  height_m: 5.0, influence_distance_m: 1.5}

control:
  max_tilt_deg: 14.0           # autopilot-style tilt limit (keeps tilt <= 15 deg)

wind:
  model: dryden_like
  seed: 7
  mean_force_enu_n: [0.3, 0.0, 0.0]
  sigma_force_n: [0.3, 0.3, 0.1]
  sigma_torque_n_m: [0.01, 0.01, 0.01]
  correlation_time_s: 2.0

safety:
  max_altitude_m: 6.0

sim:
  duration_limit_s: 1200.0
