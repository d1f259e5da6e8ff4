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
gates: {mae_m_max: 0.35, rmse_m_max: 0.4, crash: must_not}
