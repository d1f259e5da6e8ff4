name: circle_fan
description: >
  The paper's real-world wind case: a fan at (0, -3, 1) m blowing along +y at 4.1 m/s,
  switched on from 3 s to 9 s, while the vehicle flies a 1 m circle.
duration_s: 12.0
seed: 15
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - type: fan_gust
    pos_w_m: [0.0, -3.0, 1.0]
    dir_w: [0.0, 1.0, 0.0]
    outlet_speed_mps: 4.1
    core_length_m: 1.5
    spread_rad: 0.5
    on_s: [[3.0, 9.0]]
  - {type: actuator_noise, std_n: 0.05}
controller: {type: px4_pid}
gates: {mae_m_max: 0.095, rmse_m_max: 0.11, crash: must_not}  # measured MAE 0.0756, RMSE 0.0840 m (px4_pid, 2026-12-13); limits 1.25x
