"""PX4's body-rate PID (harness.core.rate_pid.RateController.update3_with_rate_dot) as a Warp
function: the one law every batched PX4 front end composes (the batched plants' front end,
harness.plants.batch_wp, and the rig's inner loop, harness.rig.batch_wp). Imports Warp: nothing
of harness.core imports this module; the batched parts do, lazily."""

# mypy: ignore-errors
# (Warp's annotations are Warp's type system, as harness.plants.batch_wp)

from __future__ import annotations

import warp as wp


@wp.func
def rate_pid_law(
    sp: wp.vec3, w: wp.vec3, rate_dot: wp.vec3, dt: float, p: wp.vec3, i: wp.vec3, d: wp.vec3, ff: wp.vec3,
    i_limit: wp.vec3, inertia: wp.vec3, integral: wp.vec3,
):  # fmt: skip
    """RateController.update3_with_rate_dot per axis: tau = J (P e + clip(int + I e dt) - D rate_dot
    + FF sp), e = sp - w; the torque setpoint (N m) and the new integral."""
    err = sp - w
    integ = integral + wp.cw_mul(i, err) * dt
    integ = wp.max(-i_limit, integ)
    integ = wp.min(i_limit, integ)
    tau = wp.cw_mul(inertia, wp.cw_mul(p, err) + integ - wp.cw_mul(d, rate_dot) + wp.cw_mul(ff, sp))
    return tau, integ
