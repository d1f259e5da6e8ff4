name: star_composite_sa_mppi
description: >
  The composite case flown by SA-MPPI (K=100, L=20) with its NMPC guidance in simtime mode
  (deterministic): wind 3 m/s plus an unmodeled 2 N force along body -z, on the star.
duration_s: 9.5
seed: 14
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: body_force, force_b_n: [0.0, 0.0, -2.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {mae_m_max: 0.016, rmse_m_max: 0.017, crash: must_not}  # measured MAE 0.0128, RMSE 0.0130 m (sa_mppi, 2026-12-13); limits 1.25x
