name: circle_wind_realtime
description: >
  SA-MPPI with the NMPC guidance in its own process on the wall clock (realtime mode): the run
  is paced to the wall clock, so it takes its duration to fly.
duration_s: 8.0
seed: 21
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: actuator_noise, std_n: 0.05}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: realtime, rate_hz: 50, max_age_s: 0.3}
# Gates per controller: 2x the worst MAE / RMSE (m) measured 2026-12-21 on the 2-CPU development
# machine (CPU, sampi run --seed; sa_mppi seeds 21-22); realtime, paced by the wall clock: it varies
# run to run.
gates:
  default: {mae_m_max: 0.016, rmse_m_max: 0.019, crash: must_not}  # sa_mppi 0.0076 / 0.0094
