# What the constraints' barrier does to a hover over a floor (README, "Constraints"): the low
# hover of tests/integration/test_constraints.py, 3 cm above a soft floor. Measured with
#   sampi suite scenarios/paper/ablations/hover_floor.yaml --controllers sa_mppi,l1_mpc --seed-list 1 --jobs 1 --out reports/suites/hover_floor
#   sampi suite scenarios/paper/ablations/hover_floor.yaml --controllers mppi --sweep controller.cost_scale=spread,raw,robust --seed-list 1 --jobs 1 --out reports/suites/hover_floor_mppi
#   sampi suite scenarios/paper/ablations/hover_floor.yaml --controllers sa_mppi --sweep controller.barrier_weight=0,0.1,1 --seed-list 1 --jobs 1 --out reports/suites/hover_floor_weight
#   python reports/paper/hover_floor.py reports/suites/hover_floor reports/suites/hover_floor_mppi reports/suites/hover_floor_weight
name: hover_floor
description: A 2 s hover at 0.3 m over a soft floor at 0.27 m (constraints.floor_m), with light actuator and process noise.
duration_s: 2.0
seed: 1
trajectory: {type: hover, altitude_m: 0.3}
constraints: {floor_m: 0.27}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
controller: {type: sa_mppi}
gates: {crash: must_not}
