# The paper suite (issue: the paper's claims, tested honestly). One file a cell of Tables II/III:
#   sampi suite scenarios/paper --controllers mppi,l1_mppi,l1_mpc,sa_mppi --seeds 10 --jobs 2
# The controllers predict with the Table I model; the plant is RotorPy's aerodynamics (rotor
# drag, induced inflow, translational lift, blade flapping, parasitic drag on the air-relative
# velocity) flying a vehicle that differs from the model: 10 % heavier, 10 % more inertia, motors
# 30 % slower (mismatch below). Nominal noise: 0.05 N per motor (actuator_noise) and 0.02 N /
# 2e-4 N m per plant step (process_noise). Wind: 3 m/s from the west as air velocity, with light
# Dryden turbulence on it. Composite: the wind plus an unmodeled constant 2 N force along body -z
# (a quarter of the weight). The controller below (SA-MPPI, simtime guidance) is the default.
name: circle_composite
description: >
  Paper Table III, composite: the wind with turbulence plus an unmodeled 2 N force along body -z. The vehicle flies a 1 m circle in 5 s at 1 m (peak 1.26 m/s; 1.94 m/s^2 in the start ramp, 1.58 on the circle).
duration_s: 7.0
seed: 103
plant: {type: rotorpy, params: table1, aero: full, mismatch: {mass: 1.10, inertia: 1.10, motor_tau: 1.30}}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: dryden, mean_wind_w_mps: [3.0, 0.0, 0.0], severity: light}
  - {type: body_force, force_b_n: [0.0, 0.0, -2.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
