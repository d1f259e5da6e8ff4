name: circle_wind_rotorpy
description: >
  circle_wind flown on RotorPy's aerodynamics (rotor drag, induced inflow, translational lift,
  blade flapping, parasitic drag on the air-relative velocity) instead of the controllers' own
  model: a 1 m circle in 5 s at 1 m altitude in a steady 3 m/s wind from the west.
duration_s: 12.0
seed: 7
vehicle: table1
plant: {type: rotorpy, params: table1, aero: full}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 7-9, sa_mppi seeds 7-8, mppi
# seeds 7-8, l1_mppi seeds 7-8, l1_mpc seeds 7-8); seeds and machines move these a little; a
# regression beyond that fails.
gates:
  default: {mae_m_max: 0.18, rmse_m_max: 0.19, crash: must_not}  # px4_pid 0.1146 / 0.1262
  sa_mppi: {mae_m_max: 0.011, rmse_m_max: 0.013}                 # sa_mppi 0.0068 / 0.0082
  mppi: {mae_m_max: 0.15, rmse_m_max: 0.15}                      # mppi 0.0934 / 0.0953
  l1_mppi: {mae_m_max: 0.14, rmse_m_max: 0.15}                   # l1_mppi 0.0918 / 0.0937
  l1_mpc: {mae_m_max: 0.091, rmse_m_max: 0.093}                  # l1_mpc 0.0605 / 0.0617
