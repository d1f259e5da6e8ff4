name: circle_wind_rotorpy
description: >
  circle_wind flown on RotorPy's aerodynamics (rotor drag, induced inflow, translational lift,
  blade flapping, parasitic drag on the air-relative velocity) instead of the controllers' own
  model: a 1 m circle in 5 s at 1 m altitude in a steady 3 m/s wind from the west.
duration_s: 12.0
seed: 7
vehicle: table1
plant: {type: rotorpy, params: table1, aero: full}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller: {type: px4_pid}
gates: {mae_m_max: 0.35, rmse_m_max: 0.4, crash: must_not}
