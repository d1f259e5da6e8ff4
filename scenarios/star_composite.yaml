name: star_composite
description: >
  Paper Table III composite case: the star in a 3 m/s wind plus an unmodeled constant
  2 N force along body -z (a quarter of the weight).
duration_s: 9.5
seed: 14
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: body_force, force_b_n: [0.0, 0.0, -2.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 14-16, sa_mppi seeds 14-15,
# mppi seeds 14-15, l1_mppi seeds 14-15, l1_mpc seeds 14-15); seeds and machines move these a
# little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.37, rmse_m_max: 0.42, crash: must_not}  # px4_pid 0.2450 / 0.2790
  sa_mppi: {mae_m_max: 0.023, rmse_m_max: 0.024}                 # sa_mppi 0.0149 / 0.0154
  mppi: {mae_m_max: 0.26, rmse_m_max: 0.27}                      # mppi 0.1716 / 0.1746
  l1_mppi: {mae_m_max: 0.12, rmse_m_max: 0.13}                   # l1_mppi 0.0776 / 0.0813
  l1_mpc: {mae_m_max: 0.077, rmse_m_max: 0.08}                   # l1_mpc 0.0512 / 0.0527
