# Ablation: SA-MPPI without its NMPC guidance (samples around its own nominal only), on the
# paper's composite star. Fly it beside ../star_composite.yaml (the same scenario, guidance on):
#   sampi suite scenarios/paper/star_composite.yaml scenarios/paper/ablations/star_composite_guidance_off.yaml --seeds 5
# or sweep the switch on one file: --sweep controller.guidance=on,off
name: star_composite_guidance_off
description: >
  Ablation of the guidance: the composite star (3 m/s wind plus an unmodeled 2 N force along
  body -z) flown by SA-MPPI with guidance off.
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
  guidance: "off"
gates: {crash: must_not}
