"""PX4's body-rate PID, the one law every PX4 front end runs: the plants' (px4_like's float and C
paths, the rotor-level plants' RateFrontEnd) and the rig's inner loop (harness.rig.inner, at PX4's
rate with its gyro filters)."""

from __future__ import annotations

import numpy as np

from harness.core.config import StrictModel
from harness.core.rotations import Array
from harness.core.vehicle import VehicleParams


class RateGains(StrictModel):
    """Body-rate PID, PX4 structure (P on error, I with a clamp, D on the measured rate, FF).

    Gains are angular accelerations per rate error so that they scale with the inertia:
    tau = J (P e + I int(e) - D d(omega)/dt + FF omega_sp). The defaults reach 90% of a roll-rate
    step in about 0.1 s with under 10% overshoot against the 33 ms motors (tests/test_plant.py).
    """

    p: tuple[float, float, float] = (25.0, 25.0, 10.0)
    i: tuple[float, float, float] = (25.0, 25.0, 10.0)
    d: tuple[float, float, float] = (0.4, 0.4, 0.0)
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    i_limit: tuple[float, float, float] = (30.0, 30.0, 15.0)  # clamp on I * int(e), rad/s^2


class RateController:
    """PX4-style body-rate PID run at the plant rate. Inputs and outputs in FLU."""

    def __init__(self, gains: RateGains, params: VehicleParams) -> None:
        self.p = np.asarray(gains.p)
        self.i = np.asarray(gains.i)
        self.d = np.asarray(gains.d)
        self.ff = np.asarray(gains.ff)
        self.i_limit = np.asarray(gains.i_limit)
        self.inertia = params.inertia
        self._gains = tuple(zip(gains.p, gains.i, gains.d, gains.ff, gains.i_limit, params.inertia_kgm2, strict=True))
        self._integral = [0.0, 0.0, 0.0]
        self._prev: tuple[float, float, float] | None = None

    @property
    def integral(self) -> Array:
        return np.array(self._integral)

    @property
    def prev_rate(self) -> Array | None:
        return None if self._prev is None else np.array(self._prev)

    def reset(self) -> None:
        self._integral = [0.0, 0.0, 0.0]
        self._prev = None

    def update(self, rate_sp_radps: Array, rate_radps: Array, dt_s: float) -> Array:
        """The torque setpoint (3,), N m."""
        sp = np.asarray(rate_sp_radps, dtype=float).tolist()
        rate = np.asarray(rate_radps, dtype=float).tolist()
        return np.array(self.update3(sp[0], sp[1], sp[2], rate[0], rate[1], rate[2], dt_s))

    def update3(
        self, sp_x: float, sp_y: float, sp_z: float, w_x: float, w_y: float, w_z: float, dt_s: float
    ) -> tuple[float, float, float]:
        """update() on floats (the plants' 1 kHz path; the same operations, per axis)."""
        prev = self._prev
        if prev is None:  # no previous rate: no derivative term
            dot_x = dot_y = dot_z = 0.0
        else:
            dot_x, dot_y, dot_z = (w_x - prev[0]) / dt_s, (w_y - prev[1]) / dt_s, (w_z - prev[2]) / dt_s
        return self.update3_with_rate_dot(sp_x, sp_y, sp_z, w_x, w_y, w_z, dot_x, dot_y, dot_z, dt_s)

    def update3_with_rate_dot(
        self, sp_x: float, sp_y: float, sp_z: float, w_x: float, w_y: float, w_z: float, dot_x: float, dot_y: float,
        dot_z: float, dt_s: float,
    ) -> tuple[float, float, float]:
        """update3 with the rates' derivative given (PX4 takes it from its own filtered gyro
        derivative: harness.rig.inner)."""
        integral = self._integral
        gx, gy, gz = self._gains
        tx = self._axis(0, sp_x, w_x, dot_x, gx, integral, dt_s)
        ty = self._axis(1, sp_y, w_y, dot_y, gy, integral, dt_s)
        tz = self._axis(2, sp_z, w_z, dot_z, gz, integral, dt_s)
        self._prev = (w_x, w_y, w_z)
        return tx, ty, tz

    @staticmethod
    def _axis(j: int, sp: float, w: float, rate_dot: float, gains: tuple[float, ...], integral: list[float],
              dt_s: float) -> float:  # fmt: skip
        """One axis of update3: its torque, its integral updated in place."""
        p, i, d, ff, lim, inertia = gains
        err = sp - w
        integ = integral[j] + i * err * dt_s
        integ = -lim if -lim > integ else integ  # _clip(integ, -lim, lim) inline: max, then min
        integ = lim if lim < integ else integ
        integral[j] = integ
        return inertia * (p * err + integ - d * rate_dot + ff * sp)
