name: lemniscate_wind
description: Paper Table III, lemniscate in a steady 3 m/s wind from the south-west.
duration_s: 16.0
seed: 12
trajectory: {type: lemniscate, size_m: 1.5, period_s: 8.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [2.1, 2.1, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 12-14, sa_mppi seeds 12-13,
# mppi seeds 12-13, l1_mppi seeds 12-13, l1_mpc seeds 12-13); seeds and machines move these a
# little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.15, rmse_m_max: 0.18, crash: must_not}  # px4_pid 0.0974 / 0.1149
  sa_mppi: {mae_m_max: 0.0088, rmse_m_max: 0.011}                # sa_mppi 0.0059 / 0.0069
  mppi: {mae_m_max: 0.12, rmse_m_max: 0.12}                      # mppi 0.0783 / 0.0800
  l1_mppi: {mae_m_max: 0.12, rmse_m_max: 0.12}                   # l1_mppi 0.0781 / 0.0799
  l1_mpc: {mae_m_max: 0.078, rmse_m_max: 0.079}                  # l1_mpc 0.0514 / 0.0523
