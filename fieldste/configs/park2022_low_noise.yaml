# The test protocol of Park, Ladosz & Oh (RA-L 2022; code mkpark2017/gym_ste_v2 + IROS_RDDPG-STE), as recorded in
# fieldste/benchmarks/park2022/README.md. Every difference from Table I: docs/conventions.md, "park2022".
# Noise (s_env, s_m) = (0.1, 0.05): the generator hard-coded in their code from 21 Feb 2022 on (their filter kept
# (0.2, 0.1); ours models the generator). Run it on their fixed test set, --scenarios park2022.
# 300 steps is their DRL test limit; their infotaxis/entrotaxis tests stop at 150 (evaluate --max-steps 150).
name: park2022_low_noise
area_m: [60.0, 60.0]
step_m: 4.0                  # agent_v 4 m/s x delta_t 1 s
max_steps: 300
success_radius_m: 1.0        # eps: the particle mean within 1 m of the source
plume:
  q_mg_s: [1000.0, 3000.0]
  tau_s: [500.0, 1500.0]
  D_m2_s: [5.0, 15.0]
  V_m_s: [0.0, 4.0]
  chi_deg: [0.0, 360.0]
  source_margin_m: 12.0      # source U[12, 48]^2
  min_start_distance_m: 18.0 # their training env redraws a start closer than 0.3 x 60 m (test starts: 36-63 m)
sensor:
  model: park_truncated      # truth max(C - 0.2, 0); c1 ~ N(C', s_env) and z ~ N(c1, s_m c1), redrawn until >= 0
  truth_offset: 0.2          # conc_eps
  sigma_env: 0.1             # env_sig (the hard-coded generator value)
  beta: 0.05                 # sensor_sig_m (the hard-coded generator value)
filter:
  n_particles: 2000
  prior_q_mg_s: [0.0, 5000.0]  # their q prior U[0, max_q]
  stop_rule: park_normalised   # sqrt(var_x/60^2 + var_y/60^2 + var_q/5000^2) < conv_eps
  stop_normalised: 0.05
wind_noise:
  angle_deg: 5.0             # _wind_sensor: U[phi - 5 deg, phi + 5 deg] at every reading
  speed_m_s: 0.1             # U[V - 0.1, V + 0.1]
