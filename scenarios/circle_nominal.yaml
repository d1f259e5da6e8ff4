name: circle_nominal
description: Paper Table II, circle, nominal conditions (actuator and minor process noise only).
duration_s: 12.0
seed: 11
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 11-13, sa_mppi seeds 11-12,
# mppi seeds 11-12, l1_mppi seeds 11-12, l1_mpc seeds 11-12); seeds and machines move these a
# little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.097, rmse_m_max: 0.1, crash: must_not}  # px4_pid 0.0646 / 0.0660
  sa_mppi: {mae_m_max: 0.0091, rmse_m_max: 0.012}                # sa_mppi 0.0060 / 0.0074
  mppi: {mae_m_max: 0.02, rmse_m_max: 0.022}                     # mppi 0.0133 / 0.0140
  l1_mppi: {mae_m_max: 0.021, rmse_m_max: 0.022}                 # l1_mppi 0.0137 / 0.0145
  l1_mpc: {mae_m_max: 0.0034, rmse_m_max: 0.0051}                # l1_mpc 0.0022 / 0.0034
