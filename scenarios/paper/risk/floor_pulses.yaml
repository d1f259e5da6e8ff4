# Risk scenario 1 (issue 25; pre-registered in reports/paper/risk/PREREGISTRATION.md): a low circle
# 3 cm above a soft floor, with unmodeled downward pulses. The plant and its mismatch are the paper
# suite's (scenarios/paper/*.yaml: RotorPy's aerodynamics, 10 % heavier, 10 % more inertia, motors
# 30 % slower), the noise is the nominal cells'. The pulses: 6 N along body -z (0.8 g on this
# vehicle), 0.25 s long, at seeded Poisson times, one every 1.5 s on average: no controller can
# know when the next comes, and none models it. The constraint is soft (constraints: the barrier
# in every controller's cost, violations in summary.json); the crash line (limits) is the ground.
name: risk_floor_pulses
description: >
  A 1 m circle at 0.30 m over a floor at 0.27 m (constraints.floor_m), with unmodeled 6 N
  downward body pulses of 0.25 s at seeded Poisson times (1 every 1.5 s on average).
duration_s: 10.0
seed: 1001
plant: {type: rotorpy, params: table1, aero: full, mismatch: {mass: 1.10, inertia: 1.10, motor_tau: 1.30}}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 0.30, ramp_s: 1.0}
constraints: {floor_m: 0.27, margin_m: 0.02}
disturbances:
  - {type: force_pulses, force_b_n: [0.0, 0.0, -6.0], width_s: 0.25, rate_hz: 0.667, start_s: 1.0}
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
controller:
  type: sa_mppi
  nmpc_guidance: {mode: simtime, rate_hz: 50, latency_s: 0.01}
  # the sampler of the pre-registered sweep (reports/paper/risk/PREREGISTRATION.md, "Settings"):
  # gamma in its stated unit (Eq. 6's scale from the mean cost alone), and a model uncertainty in
  # the nested rollouts that depends on the control (thrust gain and mass 5 %, 0.08 rad/s on the
  # rates, 10 ms of input delay, each held per rollout)
  cost_scale: robust
  thrust_gain_std: 0.05
  mass_std: 0.05
  rate_w_std_radps: [0.08, 0.08, 0.08]
  delay_std_s: 0.01
  uncertainty_process: held
gates: {crash: must_not}
