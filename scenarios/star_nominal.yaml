name: star_nominal
description: Paper Table II, the aggressive star, nominal conditions.
duration_s: 9.5
seed: 13
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
gates: {mae_m_max: 0.11, rmse_m_max: 0.12, crash: must_not}  # measured MAE 0.0840, RMSE 0.0891 m (px4_pid, 2026-12-13); limits 1.25x
