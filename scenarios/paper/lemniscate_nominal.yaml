# The paper suite (sampi suite scenarios/paper --controllers ...): lemniscate, nominal. The controller
# below (SA-MPPI, NMPC guidance in simtime mode) is the default; --controllers replaces it.
# Plant px4_like for now (the fidelity work moves the paper suite to rotorpy).
name: lemniscate_nominal
description: >
  Paper Table II, nominal: actuator and minor process noise only. The vehicle flies a 1.5 m lemniscate in 8 s at 1 m.
duration_s: 16.0
seed: 201
plant: {type: px4_like}
trajectory: {type: lemniscate, size_m: 1.5, period_s: 8.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
