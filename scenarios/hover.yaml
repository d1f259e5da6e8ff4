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
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 1-3, sa_mppi seeds 1-2, mppi
# seeds 1-2, l1_mppi seeds 1-2, l1_mpc seeds 1-2; over MAVLink: sampi sim-vehicle --lockstep
# --scenario scenarios/hover.yaml and sampi run --backend mavlink --controller C, seed 1 (sa_mppi
# seeds 1-2)); seeds and machines move these a little; a regression beyond that fails.
gates:
  default: {mae_m_max: 0.0028, rmse_m_max: 0.003, crash: must_not}  # px4_pid 0.0015 / 0.0016; over MAVLink 0.0018 / 0.0020
  sa_mppi: {mae_m_max: 0.0069, rmse_m_max: 0.0073}                  # sa_mppi 0.0040 / 0.0045; over MAVLink 0.0046 / 0.0049
  mppi: {mae_m_max: 0.017, rmse_m_max: 0.018}                       # mppi 0.0109 / 0.0113
  l1_mppi: {mae_m_max: 0.017, rmse_m_max: 0.017}                    # l1_mppi 0.0109 / 0.0112
  l1_mpc: {mae_m_max: 0.00049, rmse_m_max: 0.00057}                 # l1_mpc 0.00032 / 0.00038
