"""Config bases shared by every role: strict, frozen, finite.

`StrictModel` refuses unknown fields and non-finite numbers (NaN, inf) anywhere: a scenario or
vehicle file holding one is invalid input, never a flight. `TrackingCost` and `RateLoop` are the
one definition of the tracking-cost weights and of the rate-loop model that the MPPI samplers and
the NMPC share, so that an override reaches both.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ControllerConfigBase(StrictModel):
    """What every controller config shares: a `type` naming its registry entry."""

    type: str


class TrackingCost(StrictModel):
    """Stage cost on the state error and the input's deviation from hover; P = (1 + terminal) Q on
    the last state. Shared by the MPPI rollouts and the NMPC (the guidance and l1_mpc)."""

    q_pos: Vec3 = (20.0, 20.0, 40.0)
    q_vel: Vec3 = (2.0, 2.0, 2.0)
    q_att: float = 5.0
    q_rate: Vec3 = (0.05, 0.05, 0.05)
    r: Vec4 = (0.01, 0.05, 0.05, 0.05)
    terminal: float = Field(2.0, ge=0, description="P = (1 + terminal) Q on the last state")
    barrier_weight: float = Field(
        10.0, ge=0, description="the scenario's constraints' soft barrier (harness.core.constraints): a step's cost "
        "on a constraint's line, weight relu(v)^2 / margin_m^2 (10: the z tracking cost of a 0.5 m error); 0: the "
        "controller does not see the constraints (they are still judged)",
    )


class RateLoop(StrictModel):
    """The predictive models' view of PX4's rate loop: tau_B = J K_w (omega_cmd - omega_B)
    (harness.core.dynamics.rate_loop_torque), with the commanded rates limited."""

    rate_gain: Vec3 = Field((25.0, 25.0, 10.0), description="K_w of the rate-loop model, 1/s")
    rate_limit_radps: Vec3 = (4.0, 4.0, 2.0)
