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
gates: {mae_m_max: 0.13, rmse_m_max: 0.15, crash: must_not}  # measured MAE 0.0973, RMSE 0.1149 m (px4_pid, 2026-12-13); limits 1.25x
