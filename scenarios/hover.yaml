name: hover
description: Hold a point at 1 m with light actuator and process noise.
duration_s: 5.0
seed: 1
vehicle: table1
trajectory: {type: hover, altitude_m: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
controller: {type: px4_pid}
rates: {plant_hz: 1000, control_hz: 100}
gates: {mae_m_max: 0.0015, rmse_m_max: 0.0017, crash: must_not}  # measured MAE 0.0012, RMSE 0.0013 m (px4_pid, 2026-12-13); limits 1.25x
