"""Constraints: where the vehicle must not go, seen by every controller and every metric.

The scenario's `constraints` block (any subset), in the world frame (ENU, metres):

- floor_m: z below it violates;
- tube_m: a distance from the reference position beyond it violates (the tube's centre is the
  reference itself);
- box_m: [[x, y, z] min, [x, y, z] max]: outside the box violates;
- margin_m: the controllers' barriers start this far inside each constraint (the floor raised by
  it, the tube and the box shrunk by it), so that the vehicle is pushed back before it crosses.

`limits` stays the crash line (leaving it ends the flight); a constraint is a line the flight is
judged on (harness.metrics.violations, the gate `violation_s_max`) and that the model-predictive
controllers keep away from with a soft barrier (barrier_terms is its reference in numpy, the
Gauss-Newton NMPC's residuals).

The barrier, for the state after each horizon step, is

    weight * relu(v)^2 / margin_m^2

for every constraint given (the box: each of its six faces), v the distance the position is past
the line drawn margin_m inside the constraint (floor: floor_m + margin_m - z; tube: |p - p_ref|
- (tube_m - margin_m); box: a face moved margin_m inward). It is exactly 0 inside the lines (a flight away from
its constraints is the flight without them, bit for bit), `weight` on the constraint's own line
and 4 weight one margin beyond it; it is once differentiable (sqrt(weight) relu(v) / margin_m is a
Gauss-Newton residual) and not quadratic in the state, so the nested rollouts' variance of it is
not a re-weighting of the tracking cost (issue 25). An exponential barrier would never be 0: it
would move every flight, near its constraints or not.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from harness.core.config import StrictModel, Vec3
from harness.core.rotations import Array

CONSTRAINT_NAMES = ("floor", "tube", "box")


class Constraints(StrictModel):
    """The scenario's constraints (module docstring); every one left out is not there."""

    margin_m: float = Field(0.02, gt=0, description="the barriers start this far inside each constraint, m")
    floor_m: float | None = Field(None, description="z (world, up) below this violates, m")
    tube_m: float | None = Field(None, gt=0, description="a distance from the reference position beyond this "
                                 "violates, m")  # fmt: skip
    box_m: tuple[Vec3, Vec3] | None = Field(None, description="[[x, y, z] min, [x, y, z] max] (world ENU, m): "
                                            "outside violates")  # fmt: skip

    @field_validator("tube_m")
    @classmethod
    def _tube_wider_than_margin(cls, v: float | None, info: ValidationInfo) -> float | None:
        margin = info.data.get("margin_m")
        if v is not None and margin is not None and v <= margin:
            raise ValueError(
                f"must be more than margin_m ({margin:g}): the barrier starts margin_m inside the tube, and the "
                "reference is its centre"
            )
        return v

    @field_validator("box_m")
    @classmethod
    def _box_wider_than_margins(cls, v: tuple[Vec3, Vec3] | None, info: ValidationInfo) -> tuple[Vec3, Vec3] | None:
        margin = info.data.get("margin_m")
        if v is None or margin is None:
            return v
        for axis, lo, hi in zip("xyz", v[0], v[1], strict=True):
            if hi - lo <= 2 * margin:
                raise ValueError(
                    f"the box's {axis} max must exceed its min by more than twice margin_m ({2 * margin:g} m): the "
                    f"barrier starts margin_m inside each face (got {axis} from {lo:g} to {hi:g})"
                )
        return v

    @property
    def given(self) -> tuple[str, ...]:
        """The names of the constraints set, in CONSTRAINT_NAMES' order."""
        return tuple(n for n in CONSTRAINT_NAMES if getattr(self, f"{n}_m") is not None)

    def __bool__(self) -> bool:
        return bool(self.given)


def barrier_lines(c: Constraints) -> dict[str, Any]:
    """Where each barrier starts (margin_m inside its constraint): floor_z (m), tube_r (m), box_lo
    and box_hi (3 each, m); None for a constraint not given."""
    m = c.margin_m
    return {
        "floor_z": None if c.floor_m is None else c.floor_m + m,
        "tube_r": None if c.tube_m is None else c.tube_m - m,
        "box_lo": None if c.box_m is None else tuple(v + m for v in c.box_m[0]),
        "box_hi": None if c.box_m is None else tuple(v - m for v in c.box_m[1]),
    }


def barrier_terms(pos_w_m: Array, ref_pos_w_m: Array, c: Constraints) -> tuple[Array, Array]:
    """The barrier's arguments v for positions (n, 3) against reference positions (n, 3): how far
    each is past each barrier's line (negative inside), (n, m), and dv/dp, (n, m, 3); the m columns
    are the floor's, the tube's and the box's six faces (x, y, z min, then max), those given.

    The barrier (the module docstring) is weight relu(v)^2 / margin_m^2 summed over the columns."""
    lines = barrier_lines(c)
    p = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    n = len(p)
    vs: list[Array] = []
    grads: list[Array] = []
    if lines["floor_z"] is not None:
        vs.append(lines["floor_z"] - p[:, 2])
        grads.append(np.tile([0.0, 0.0, -1.0], (n, 1)))
    if lines["tube_r"] is not None:
        e = p - np.asarray(ref_pos_w_m, dtype=float).reshape(-1, 3)
        d = np.linalg.norm(e, axis=1)
        vs.append(d - lines["tube_r"])
        grads.append(np.divide(e, d[:, None], out=np.zeros_like(e), where=d[:, None] > 0))
    if lines["box_lo"] is not None:
        for j in range(3):
            g = np.zeros((n, 3))
            g[:, j] = -1.0
            vs.append(lines["box_lo"][j] - p[:, j])
            grads.append(g)
        for j in range(3):
            g = np.zeros((n, 3))
            g[:, j] = 1.0
            vs.append(p[:, j] - lines["box_hi"][j])
            grads.append(g)
    if not vs:
        return np.zeros((n, 0)), np.zeros((n, 0, 3))
    return np.stack(vs, axis=1), np.stack(grads, axis=1)

