# The embedded default mission (`fieldste demo`): the lab set-up of Section V (8 m x 8 m, 0.5 m steps) on
# simulated drivers and a simulated clock, so a whole mission runs headless in seconds. Every key is optional
# (defaults in mission/config.py); this file states the ones a reader should see.
env: lab
robot_id: sim1
seed: 0
sampling:
  settle_s: 240.0            # gas released 4 minutes before the search; the background is read meanwhile
  recovery_s: 5.0            # readings are taken 5 s after arriving (sensor recovery)
  samples_to_average: 1
  background: settle
conversion:
  mode: ideal_gas            # (ppm - background) * co2_mg_m3_per_ppm(25 C, 1013.25 hPa) = 1.7989 mg/m^3 per ppm
  temperature_c: 25.0
  pressure_hpa: 1013.25
policy:                      # the shipped lab model (models/cig-sac-lab.md); `fieldste demo --policy infotaxis` runs infotaxis
  onnx: ../models/cig-sac-lab.onnx
drivers:
  kind: sim
  sim:
    background_ppm: 420.0
    gas_interval_s: 2.0      # the SCD30's measurement interval
motion:
  max_linear_mps: 0.3
  max_angular_radps: 1.0
failsafe:
  pose_max_age_s: 1.0
  sensor_errors_hold: 3
  sensor_errors_stop: 10
log:
  dir: runs
  fsync: false
