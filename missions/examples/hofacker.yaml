# A real-looking field: "Hofacker", a made-up 0.07 ha plot of winter wheat next to the PX4 SITL
# home, drawn in WGS-84 (fields/hofacker.geojson, as a GIS tool or QGroundControl would export
# it), with a farm pond (the polygon's inner ring: no-fly, no-spray) and a pear tree (a Point
# with a radius: an obstacle the APF flies around, spraying off).  The boundary is converted
# to the mission's ENU frame (origin: the PX4 SITL home) with pymap3d; `companion check` prints
# its area and the conversion error bound.  Three F450s in the field160 line formation spray it
# with MAV_CMD_DO_SET_ACTUATOR (PX4's "Peripheral via Actuator Set 1"), light turbulence.
schema_version: 1
name: hofacker
description: GeoJSON field with a pond near the PX4 SITL home, 3 vehicles, spraying commands.

field:
  boundary: fields/hofacker.geojson
  geodetic_origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}  # PX4 SITL home
  working_height_m: 2.0
  swath_width_m: 1.6
  lane_overlap_m: 0.3

vehicles:
  - {id: uav1, role: leader,   start_enu_m: [5.0, 4.0, 0.0]}
  - {id: uav2, role: follower, start_enu_m: [4.0, 3.0, 0.0]}
  - {id: uav3, role: follower, start_enu_m: [4.0, 5.0, 0.0]}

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

wind:                          # light seeded turbulence
  model: dryden_like
  seed: 11
  mean_force_enu_n: [0.2, 0.1, 0.0]
  sigma_force_n: [0.2, 0.2, 0.05]
  sigma_torque_n_m: [0.005, 0.005, 0.005]
  correlation_time_s: 2.0

safety:
  max_altitude_m: 6.0

sim:
  duration_limit_s: 1200.0

spray:                         # PX4 sprayer: pump on "Peripheral via Actuator Set 1"
  command: do_set_actuator     # MAV_CMD_DO_SET_ACTUATOR, param1 = +1 on / -1 off
  actuator: 1
  on_value: 1.0
  off_value: -1.0
  min_ground_speed_m_s: 0.3    # off at the stops of the lane ends
  detour_off_m: 0.5            # off while an obstacle detour takes the vehicle off its lane
