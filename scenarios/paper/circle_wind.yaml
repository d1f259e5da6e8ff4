# The paper suite (sampi suite scenarios/paper --controllers ...): circle, wind. The controller
# below (SA-MPPI, NMPC guidance in simtime mode) is the default; --controllers replaces it.
# Plant px4_like for now (the fidelity work moves the paper suite to rotorpy).
name: circle_wind
description: >
  Paper Table III, wind: a steady 3 m/s wind from the west. The vehicle flies a 1 m circle in 5 s at 1 m.
duration_s: 12.0
seed: 102
plant: {type: px4_like}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
