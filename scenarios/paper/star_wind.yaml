# The paper suite (sampi suite scenarios/paper --controllers ...): star, wind. The controller
# below (SA-MPPI, NMPC guidance in simtime mode) is the default; --controllers replaces it.
# Plant px4_like for now (the fidelity work moves the paper suite to rotorpy).
name: star_wind
description: >
  Paper Table III, wind: a steady 3 m/s wind from the west. The vehicle flies the aggressive 1.5 m star in 8 s at 1 m.
duration_s: 9.5
seed: 302
plant: {type: px4_like}
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
