# A simulated mission (simulated drivers, simulated time): the same set-up as lab-limo.yaml without hardware.
#   fieldste mission --config deploy/sim.yaml                (a few seconds)
#   fieldste demo --config deploy/sim.yaml --hil --seed 50   (the real drivers against the emulators, real time,
#       about a minute: the hil demo stops after 25 steps; infotaxis solves seed 50 in about 12, seed 7 in about 46)
env: lab
robot_id: sim1
seed: 7
sampling:
  settle_s: 240.0
  recovery_s: 5.0
  background: settle
conversion:
  mode: ideal_gas
policy: infotaxis
drivers:
  kind: sim
  sim:
    background_ppm: 420.0
    gas_interval_s: 2.0
    pose_rate_hz: 10.0
failsafe:
  geofence_margin_m: 0.0
telemetry:
  enabled: false
log:
  dir: runs
  fsync: false
