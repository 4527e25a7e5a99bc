# Environment 2 of the paper (Table I): high turbulence, higher environmental and sensor noise.
name: env2
area_m: [60.0, 60.0]
step_m: 2.0
max_steps: 300
success_radius_m: 1.0
plume:
  q_mg_s: [500.0, 3000.0]
  tau_s: [200.0, 1500.0]
  D_m2_s: [2.0, 15.0]
  V_m_s: [0.0, 5.0]
  chi_deg: [0.0, 360.0]
sensor:
  sigma_env: 0.5
  beta: 0.4
  clip_at_zero: false
info:
  n_particles: 0
