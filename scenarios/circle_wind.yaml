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
gates: {mae_m_max: 0.13, rmse_m_max: 0.15, crash: must_not}  # measured MAE 0.1026, RMSE 0.1159 m (px4_pid, 2026-12-13); limits 1.25x
