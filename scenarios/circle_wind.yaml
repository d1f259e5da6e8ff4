name: circle_wind
description: A 1 m circle in 5 s at 1 m altitude in a steady 3 m/s wind from the west.
duration_s: 12.0
seed: 7
vehicle: table1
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
  default: {mae_m_max: 0.16, rmse_m_max: 0.18, crash: must_not}  # px4_pid 0.1028 / 0.1162
  sa_mppi: {mae_m_max: 0.0093, rmse_m_max: 0.012}                # sa_mppi 0.0061 / 0.0076
  mppi: {mae_m_max: 0.12, rmse_m_max: 0.13}                      # mppi 0.0790 / 0.0806
  l1_mppi: {mae_m_max: 0.12, rmse_m_max: 0.13}                   # l1_mppi 0.0791 / 0.0807
  l1_mpc: {mae_m_max: 0.079, rmse_m_max: 0.08}                   # l1_mpc 0.0520 / 0.0528
