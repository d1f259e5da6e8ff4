# Risk scenario 3 (issue 25; pre-registered in reports/paper/risk/PREREGISTRATION.md): the paper's
# real condition (Fig. 9): a fan's jet crossing the circle, here inside a 0.02 m tube around the
# reference. The fan is scenarios/circle_fan.yaml's (at (0, -3, 1) m blowing along +y, 4.1 m/s at
# its outlet, a 1.5 m core, on from 3 s to 9 s); the plant is the paper suite's RotorPy vehicle and
# mismatch, with light Dryden turbulence on no mean wind.
name: risk_fan_tube
description: >
  A 1 m circle crossing a fan's jet (4.1 m/s at the outlet, on from 3 s to 9 s), inside a 0.10 m
  tube around the reference (constraints.tube_m), with light turbulence.
duration_s: 12.0
seed: 3001
plant: {type: rotorpy, params: table1, aero: full, mismatch: {mass: 1.10, inertia: 1.10, motor_tau: 1.30}}
trajectory: {type: circle, radius_m: 1.0, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}
constraints: {tube_m: 0.02, margin_m: 0.01}
disturbances:
  - type: fan_gust
    pos_w_m: [0.0, -3.0, 1.0]
    dir_w: [0.0, 1.0, 0.0]
    outlet_speed_mps: 4.1
    core_length_m: 1.5
    spread_rad: 0.5
    on_s: [[3.0, 9.0]]
  - {type: dryden, mean_wind_w_mps: [0.0, 0.0, 0.0], severity: light}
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
