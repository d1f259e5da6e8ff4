# Risk scenario 2 (issue 25; pre-registered in reports/paper/risk/PREREGISTRATION.md): a heavy
# vehicle near its thrust limit on the paper's sharp star, with the battery sagging. The plant is
# fixtures/vehicles/heavy_1600g (Table I's quadrotor with a payload: 1.6 kg on the same 8 N motors,
# known to the controllers) flown as the paper suite's RotorPy plant with its mismatch (10 % heavier
# than the model, 10 % more inertia, motors 30 % slower), and the rig's battery losing 15 % of every
# motor's thrust over the 10.5 s. The star's peak acceleration (6.29 m/s^2) then asks for about
# 1.76 kg * 11.65 m/s^2 = 20.5 N of the 32 N the motors give at full command (64 %), and 75 % of
# the 27.2 N left at the end, with the rate loop's torque on top. (At 2.0 kg, 80 % and 94 %, every
# controller tried fell out of the sky in the first 2 s: not a scenario where risk can be weighed.)
# The constraint is a 0.15 m tube around the reference (the star's corners are where a saturated
# vehicle leaves it).
name: risk_heavy_star_sag
description: >
  The sharp star with a 1.6 kg vehicle on Table I's motors (thrust-to-weight 2.04, 10 % heavier
  than its model) and a battery losing 15 % of its thrust over the flight, inside a 0.15 m tube around the reference (constraints.tube_m).
duration_s: 10.5
seed: 2001
vehicle: heavy_1600g
plant: {type: rotorpy, params: heavy_1600g, aero: full, mismatch: {mass: 1.10, inertia: 1.10, motor_tau: 1.30}}
rig: {battery: {sag_frac: 0.15, over_s: 10.5}}
trajectory: {type: sharp_star, size_m: 1.5, period_s: 10.0, altitude_m: 1.0}
constraints: {tube_m: 0.15, margin_m: 0.03}
disturbances:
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
