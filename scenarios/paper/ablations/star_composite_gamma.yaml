# Ablation: the sensitivity weight gamma of SA-MPPI (Eq. 13) on the paper's composite star.
# The file flies gamma = 0 (no sensitivity term); the sweep draws MAE against gamma:
#   sampi suite scenarios/paper/ablations/star_composite_gamma.yaml --sweep controller.gamma=0,0.01,0.02,0.05 --seeds 5
name: star_composite_gamma
description: >
  Ablation of the sensitivity term: the composite star flown by SA-MPPI with gamma = 0 (sweep
  controller.gamma to draw MAE against it).
duration_s: 9.5
seed: 303
plant: {type: px4_like}
trajectory: {type: star, size_m: 1.5, period_s: 8.0, sharpness: 0.6, altitude_m: 1.0, ramp_s: 1.0}
disturbances:
  - {type: wind, vel_w_mps: [3.0, 0.0, 0.0]}
  - {type: body_force, force_b_n: [0.0, 0.0, -2.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise}
controller:
  type: sa_mppi
  gamma: 0.0
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
