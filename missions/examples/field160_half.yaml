# field160 on half its length, for the one-companion-per-drone flights (companion fly --sitl
# --distributed, tests/integration/test_fly_distributed_sitl.py): an 8 m x 10 m field (three
# lanes), only the tree on uav3's track of the second lane, ~65 s of mission.  Everything else
# (vehicles, formation, graph, wind, control) is field160's.
schema_version: 1
name: field160_half
description: >-
  field160 on half its length: 3 F450 quadrotors (leader + 2 followers, straight line, 1 m
  spacing) cover an 8 m x 10 m field around one tree under the paper's wind.

field:
  # 16 m (East) x 10 m (North) = 160 m^2. The paper gives only the area; this rectangle
  # contains the paper's leader start [0.5, 0.5]; the followers start 1 m west of it.
  boundary_enu_m: [[0.0, -5.0], [8.0, -5.0], [8.0, 5.0], [0.0, 5.0]]
  working_height_m: 2.0        # spray height [m]
  swath_width_m: 1.6           # per vehicle; 0.6 m overlap with the neighbour 1 m away
  lane_overlap_m: 0.3          # overlap between neighbouring passes [m]
  geodetic_origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}  # PX4 SITL home

vehicle_model:                 # DJI F450, paper section V; the rest defaults to QuadrotorParams
  mass_kg: 1.6
  inertia_kg_m2: [0.0232, 0.0249, 0.0342]
  arm_length_m: 0.2
  gravity_m_s2: 9.8
  max_thrust_per_motor_n: 8.0  # 2212/920kV + 10x4.5 on 3S

vehicles:                      # paper: xi_1(0), xi_2(0), xi_3(0)
  - id: uav1
    role: leader
    start_enu_m: [0.5, 0.5, 0.01]
    start_yaw_deg: 0.0
    mavlink: {url: "udpin:0.0.0.0:14540", system_id: 1}
  - id: uav2
    role: follower
    start_enu_m: [-1.0, -2.0, 0.01]
    start_yaw_deg: 0.0
    mavlink: {url: "udpin:0.0.0.0:14541", system_id: 2}
  - id: uav3
    role: follower
    start_enu_m: [-1.0, 2.0, 0.01]
    start_yaw_deg: 0.0
    mavlink: {url: "udpin:0.0.0.0:14542", system_id: 3}

formation:
  offsets_enu_m:               # straight line across the lanes, 1 m between neighbours (Fig. 3)
    uav1: [0.0, 0.0, 0.0]
    uav2: [0.0, -1.0, 0.0]
    uav3: [0.0, 1.0, 0.0]
  receive_from:                # eq. (35): b_2 = 1 (uav2 hears the leader), a_32 = 1
    uav2: {uav1: 1.0}
    uav3: {uav2: 1.0}

obstacles:                     # trees (vertical cylinders)
  # field160's tree3, on uav3's track (y = +1) of the second lane (lanes y = 3.3, 0, -3.3)
  - {id: tree3, center_enu_m: [5.0, 1.0], radius_m: 0.25, height_m: 4.0, influence_distance_m: 1.5}

guidance:                      # see docs/mission-schema.md#guidance
  k_attraction: 3.0            # k_a, Table I
  k_repulsion: 0.5             # k_r, Table I
  cruise_speed_m_s: 1.0
  vertical_speed_m_s: 0.5
  max_accel_m_s2: 1.0
  max_jerk_m_s3: 2.0
  vortex_gain: 1.0             # tangential term against APF local minima
  max_repulsive_accel_m_s2: 8.0
  max_deflection_accel_m_s2: 1.0    # 1.5 outran PX4's attitude lag (docs/paper-notes.md)
  max_deflection_speed_m_s: 1.0
  planning_margin_m: 0.3
  prediction_s: 0.6            # field looked up 0.6 s ahead (default 0.4): earlier, gentler detours
  lane_heading_deg: 0.0        # lanes run East-West (along the 16 m side)

control:
  rate_hz: 100
  max_tilt_deg: 14.0          # autopilot-style tilt limit of the desired attitude (eq. 4)
  yaw_deg: boot               # hold the heading each vehicle reports before take-off (boot
                               # heading: sim 0 = East from start_yaw_deg, --sitl North)
  max_thrust_fraction: 0.9
  min_thrust_fraction: 0.1
  velocity_blend_omega_rad_s: 3.0   # PX4's EKF velocity made consistent with its position
                                    # below 3 rad/s (companion/velocity_blend.py, paper-notes)
  position:                    # Table I, same on x/y/z (see docs/notes/mission.md for the rest)
    c1: 1.0
    c2: 2.031
    c3: 0.051
    alpha: 0.25
    rho1: 1.2
    rho2: 3.0
    lambda: 0.5                # Table I says 1.2, outside the required 0 < lambda < 1
    k1_init: 2.0               # not in the paper (formation notes)
    k2_init: 0.5
    sig_mode: smooth
    sig_eps: 0.02
    sign_mode: tanh
    sign_eps: 0.02
    adaptive: bounded
    leak_per_s: 0.05
    k1_max: 8.0
    k2_max: 5.0
    adapt_dead_zone_m_s: 0.3   # |s| of estimate noise does not ratchet up k1, k2 (paper-notes)
  attitude:                    # Table I, phi/theta/psi (run by the autopilot's inner loop)
    c1: 1.5
    c2: 12.0
    c3: 0.2
    alpha: 0.2
    rho1: 2.0
    rho2: 4.0
    lambda: 0.8                # Table I says 1.2 (see above)
    k1_init: 15.0              # not in the paper (dynamics notes)
    k2_init: 5.0
    sig_mode: smooth
    sig_eps: 0.005
    sign_mode: tanh
    sign_eps: 0.01
    adaptive: bounded
    leak_per_s: 0.1
    k1_max: 40.0
    k2_max: 20.0

autopilot:
  inner_loop: px4              # PX4's attitude/rate control (default; docs/px4-inner-loop.md);
                               # --inner-loop aiftsmc flies the paper's attitude AIFTSMC (eqs 24-31)
  physics_rate_hz: 1000
  command_filter_omega_rad_s: 25.0   # desired-angle derivatives for eq. (27)

wind:
  model: paper                 # section V d_ext(t), exact
  force_scale: [1.0, 1.0, 1.0]
  # The paper's yaw torque 0.5cos(0.5t) N m is twice what an F450's rotors can counter at
  # hover (QuadrotorParams.max_yaw_torque_at_hover_n_m = 4 * 0.016 m * 3.92 N = 0.25 N m):
  # with scale 1 the yaw motors pin at 0 N and yaw is lost (> 90 deg), see
  # tests/sim_bridge/test_wind.py::test_that_the_paper_yaw_torque_saturates_the_f450_rotors...
  # field160 scales the yaw torque to 0.15 N m (inside the authority, yaw held within 5 deg).
  # Set the last factor to 1.0 to fly the paper-literal disturbance.
  torque_scale: [1.0, 1.0, 0.3]

timing:
  hover_after_takeoff_s: 3.0
  transient_s: 10.0            # metrics: "after the initial 10 s"
  land_timeout_s: 60.0

safety:
  min_separation_m: 0.7
  min_obstacle_clearance_m: 0.3
  max_tilt_deg: 35.0
  geofence_margin_m: 3.0
  max_altitude_m: 6.0
  link_loss_action: hold
  link_timeout_s: 1.0

sim:
  duration_limit_s: 900.0
  seed: 0

transport:
  setpoint_rate_hz: 100
  heartbeat_rate_hz: 1
