# Ablation (Fig. 7): the sensitivity weight gamma of SA-MPPI (Eq. 13) on the paper's composite
# star, the conditions of ../star_composite.yaml. The file flies gamma = 0; the sweep draws MAE,
# RMSE and crashes against gamma:
#   sampi suite scenarios/paper/ablations/star_composite_gamma.yaml --sweep controller.gamma=0,0.02,0.1,0.5,2 --seeds 10
# (reports/paper/gamma: every gamma > 0 came out slightly worse; SA-MPPI's default gamma is 0 for it)
name: star_composite_gamma
description: >
  Ablation of the sensitivity term: the composite star flown by SA-MPPI with gamma = 0 (sweep
  controller.gamma to draw MAE against it).
duration_s: 10.5
seed: 303
plant: {type: rotorpy, params: table1, aero: full, mismatch: {mass: 1.10, inertia: 1.10, motor_tau: 1.30}}
trajectory: {type: sharp_star, size_m: 1.5, period_s: 10.0, altitude_m: 1.0}
disturbances:
  - {type: dryden, mean_wind_w_mps: [3.0, 0.0, 0.0], severity: light}
  - {type: body_force, force_b_n: [0.0, 0.0, -2.0]}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
controller:
  type: sa_mppi
  gamma: 0.0
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
gates: {crash: must_not}
