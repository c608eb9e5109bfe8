# No wind, no obstacles: the smallest useful mission (two vehicles), for checking the
# control chain in isolation.  Uses the PX4-style attitude P + rate PID inner loop, like
# the one the companion meets on a real drone, and lands on link loss.
schema_version: 1
name: calm
description: Two vehicles, 10 m x 6 m field, no wind, no obstacles, PX4-style inner loop.

field:
  boundary_enu_m: [[0, 0], [10, 0], [10, 6], [0, 6]]
  working_height_m: 2.0
  swath_width_m: 1.5

vehicles:
  - id: lead
    role: leader
    start_enu_m: [1.0, 1.0, 0.0]
    mavlink: {system_id: 1}
  - id: wing
    role: follower
    start_enu_m: [1.0, 2.5, 0.0]
    mavlink: {system_id: 2}

formation:
  offsets_enu_m:
    lead: [0, 0, 0]
    wing: [0, 1.5, 0]
  receive_from:
    wing: {lead: 1.0}

obstacles: []

wind:
  model: none

autopilot:
  inner_loop: px4_pid
  hover_thrust: 0.49           # MPC_THR_HOVER of an F450 on 3S (1.6 kg * 9.8 / (4 * 8 N))

safety:
  link_loss_action: land

sim:
  duration_limit_s: 300.0
