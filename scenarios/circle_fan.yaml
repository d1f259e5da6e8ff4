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
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 15-17, sa_mppi seeds 15-16,
# mppi seeds 15-16, l1_mppi seeds 15-16, l1_mpc seeds 15-16); seeds and machines move these a
# little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.12, rmse_m_max: 0.13, crash: must_not}  # px4_pid 0.0757 / 0.0840
  sa_mppi: {mae_m_max: 0.0097, rmse_m_max: 0.013}                # sa_mppi 0.0064 / 0.0082
  mppi: {mae_m_max: 0.053, rmse_m_max: 0.061}                    # mppi 0.0348 / 0.0405
  l1_mppi: {mae_m_max: 0.053, rmse_m_max: 0.061}                 # l1_mppi 0.0347 / 0.0402
  l1_mpc: {mae_m_max: 0.029, rmse_m_max: 0.038}                  # l1_mpc 0.0190 / 0.0249
