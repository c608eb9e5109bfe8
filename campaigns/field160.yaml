# The field160 Monte Carlo campaign of docs/campaign.md (issue 13 asks for >= 200 flights
# per controller: flights_per_controller: 200).  Conditions per flight index are the same
# for every controller.
version: 1
name: field160
mission: ../missions/field160.yaml
controllers: [aiftsmc, linear_smc, pid, px4_position]
flights_per_controller: 200
seed: 13
ranges:
  wind_scale: [0.0, 2.0]
  turbulence_scale: [0.0, 1.0]
  gust_scale: [0.0, 1.0]
  mass_factor: [0.8, 1.2]
  estimator_scale: [0.0, 1.5]
  ideal_estimate_fraction: 0.2
  setpoint_delay_s: [0.0, 0.08]
  start_heading_spread_deg: 30
  rotor_thrust_loss: [0.1, 0.3]
  rotor_loss_fraction: 0.5
