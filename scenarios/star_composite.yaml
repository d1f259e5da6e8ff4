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
gates: {mae_m_max: 0.31, rmse_m_max: 0.35, crash: must_not}  # measured MAE 0.2442, RMSE 0.2784 m (px4_pid, 2026-12-13); limits 1.25x
