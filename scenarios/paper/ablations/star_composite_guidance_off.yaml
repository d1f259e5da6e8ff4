# Ablation (Fig. 6): SA-MPPI without its NMPC guidance (samples around its own nominal only), on
# the paper's composite star, the conditions of ../star_composite.yaml:
#   sampi suite scenarios/paper/star_composite.yaml scenarios/paper/ablations/star_composite_guidance_off.yaml --seeds 10
name: star_composite_guidance_off
description: >
  Ablation of the guidance: the composite star flown by SA-MPPI with guidance off.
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
  guidance: "off"
gates: {crash: must_not}
