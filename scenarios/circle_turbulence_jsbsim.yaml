name: circle_turbulence_jsbsim
description: >
  A 1 m circle in 5 s at 1 m altitude flown on JSBSim, in a steady 3 m/s wind from the west with
  JSBSim's own light Dryden turbulence (Tustin form), on a vehicle 12 % heavier than the
  controllers' model whose motors are 30 % slower.
duration_s: 12.0
seed: 7
vehicle: table1
plant:
  type: jsbsim
  aircraft: table1_quad                      # fixtures/jsbsim/table1_quad.xml
  turbulence: {model: tustin, severity: light, seed: 7}
  mismatch: {mass: 1.12, motor_tau: 1.3}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
controller: {type: px4_pid}
# Gates per controller: 1.5x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi suite --controllers ... --seeds N; px4_pid seeds 7-9, sa_mppi seeds 7-8, mppi
# seeds 7-8, l1_mppi seeds 7-8, l1_mpc seeds 7-8); seeds and machines move these a little; a
# regression beyond that fails.
gates:
  default: {mae_m_max: 0.24, rmse_m_max: 0.28, crash: must_not}  # px4_pid 0.1588 / 0.1801
  sa_mppi: {mae_m_max: 0.012, rmse_m_max: 0.013}                 # sa_mppi 0.0074 / 0.0086
  mppi: {mae_m_max: 0.14, rmse_m_max: 0.14}                      # mppi 0.0893 / 0.0912
  l1_mppi: {mae_m_max: 0.094, rmse_m_max: 0.098}                 # l1_mppi 0.0623 / 0.0650
  l1_mpc: {mae_m_max: 0.062, rmse_m_max: 0.065}                  # l1_mpc 0.0412 / 0.0428
