name: star_nominal
description: Paper Table II, the aggressive star, nominal conditions.
duration_s: 9.5
seed: 13
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 13-15, sa_mppi seeds 13-14,
# mppi seeds 13-14, l1_mppi seeds 13-14, l1_mpc seeds 13-14); seeds and machines move these a
# little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.13, rmse_m_max: 0.14, crash: must_not}  # px4_pid 0.0844 / 0.0895
  sa_mppi: {mae_m_max: 0.021, rmse_m_max: 0.022}                 # sa_mppi 0.0140 / 0.0144
  mppi: {mae_m_max: 0.031, rmse_m_max: 0.032}                    # mppi 0.0206 / 0.0212
  l1_mppi: {mae_m_max: 0.036, rmse_m_max: 0.037}                 # l1_mppi 0.0234 / 0.0240
  l1_mpc: {mae_m_max: 0.016, rmse_m_max: 0.016}                  # l1_mpc 0.0101 / 0.0103
