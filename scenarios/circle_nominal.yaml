name: circle_nominal
description: Paper Table II, circle, nominal conditions (actuator and minor process noise only).
duration_s: 12.0
seed: 11
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
gates: {mae_m_max: 0.081, rmse_m_max: 0.083, crash: must_not}  # measured MAE 0.0646, RMSE 0.0660 m (px4_pid, 2026-12-13); limits 1.25x
