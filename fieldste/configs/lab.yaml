# The real-world set-up of Section V: an 8 m x 8 m indoor gym, 0.5 m steps, a CO2 tank released 4 minutes
# before the search, windows open. Concentrations are in mg/m^3 of CO2 above the ambient background
# (1 ppm CO2 = 1.80 mg/m^3 at 25 C, 1013 hPa). Why these ranges: see docs/conventions.md ("lab config").
name: lab
area_m: [8.0, 8.0]
step_m: 0.5
max_steps: 150
success_radius_m: 0.5
plume:
  q_mg_s: [50.0, 300.0]      # about 1.7-10 L/min of CO2 from a regulated tank
  tau_s: [20.0, 200.0]       # indoor air exchange with open windows
  D_m2_s: [0.05, 0.5]        # indoor eddy diffusivity
  V_m_s: [0.0, 0.5]          # draughts through open windows
  chi_deg: [0.0, 360.0]
sensor:
  sigma_env: 30.0            # about 17 ppm: SCD30 repeatability (10 ppm) plus indoor fluctuation
  beta: 0.25
  clip_at_zero: true         # readings are ppm above background, floored at 0 by the converter
