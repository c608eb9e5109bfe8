# 20-flight smoke campaign (CI): 5 flights per controller, each cut at 12 s of the
# field160 mission (take-off and the start of the join), all conditions swept.
version: 1
name: smoke
mission: ../missions/field160.yaml
controllers: [aiftsmc, linear_smc, pid, px4_position]
flights_per_controller: 5
seed: 13
flight_duration_limit_s: 12.0
