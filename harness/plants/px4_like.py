"""A PX4-like quadrotor plant: rigid body (RK4), four lagged motors, a quad-X mixer with PX4's
desaturation priorities, and a PX4-structured body-rate PID.

It accepts what PX4 accepts in offboard mode, collective thrust plus body rates (CTBR), and also
a direct wrench (collective thrust plus body torques) for controllers that output torques.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

from harness.core import (
    CTBR,
    Array,
    Command,
    Effect,
    VehicleParams,
    Wrench,
    allocation_matrix,
    lag_alpha,
)
from harness.core.rate_pid import RateController, RateGains
from harness.plants.base import PlantConfigBase
from harness.plants.px4_like_c import N_INPUT, N_PARAMS, N_STATE, load_step


class PX4LikeConfig(PlantConfigBase):
    """The native plant: the core rigid-body dynamics (linear drag on the air-relative velocity)
    behind lagged motors, a quad-X mixer and a PX4-style rate PID."""

    type: Literal["px4_like"] = "px4_like"
    rate_gains: RateGains = Field(default_factory=RateGains)
    compiled: bool = Field(
        True,
        description="step in C (harness.plants.px4_like_c, the Python path's states bit for bit; "
        "the Python path where no C compiler works, the reason in the plant's info)",
    )


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip for one float: min(max(x, lo), hi), written out (NaN stays NaN, as there)."""
    x = lo if lo > x else x
    return hi if hi < x else x


def _max4(a: float, b: float, c: float, d: float) -> float:
    """max((a, b, c, d)) as the builtin takes it: a later item replaces the current if greater."""
    a = b if b > a else a
    a = c if c > a else a
    return d if d > a else a


def _min4(a: float, b: float, c: float, d: float) -> float:
    """min((a, b, c, d)) as the builtin takes it: a later item replaces the current if smaller."""
    a = b if b < a else a
    a = c if c < a else a
    return d if d < a else a


class Mixer:
    """Quad-X mixer: wrench -> four motor thrusts within [min, max].

    Desaturation follows PX4's priorities: roll and pitch first, then collective thrust (shifted
    uniformly to fit), then yaw (scaled down to what is left).
    """

    def __init__(self, params: VehicleParams) -> None:
        self.alloc = allocation_matrix(params)
        self.alloc_inv = np.linalg.inv(self.alloc)
        self.t_min = params.motor_thrust_min_n
        self.t_max = params.motor_thrust_max_n
        self._cols = tuple(tuple(float(v) for v in self.alloc_inv[:, c]) for c in range(4))

    def mix(self, thrust_n: float, torque_b_nm: Array) -> Array:
        tau = np.asarray(torque_b_nm, dtype=float).tolist()
        return np.array(self.mix4(float(thrust_n), tau[0], tau[1], tau[2]))

    def mix4(self, thrust_n: float, tau_x: float, tau_y: float, tau_z: float) -> list[float]:
        """mix() on floats (the plants' 1 kHz path; the same operations, written out for the four
        motors: a max or min as Python's builtins take it, a clip as _clip)."""
        lo, hi = self.t_min, self.t_max
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (y0, y1, y2, y3) = self._cols
        r0, r1 = b0 * tau_x + c0 * tau_y, b1 * tau_x + c1 * tau_y
        r2, r3 = b2 * tau_x + c2 * tau_y, b3 * tau_x + c3 * tau_y
        spread = _max4(r0, r1, r2, r3) - _min4(r0, r1, r2, r3)
        if spread > hi - lo:  # roll/pitch alone exceed the motor range: scale them down
            f = (hi - lo) / spread
            r0, r1, r2, r3 = r0 * f, r1 * f, r2 * f, r3 * f
        m0, m1, m2, m3 = a0 * thrust_n + r0, a1 * thrust_n + r1, a2 * thrust_n + r2, a3 * thrust_n + r3
        top = _max4(m0, m1, m2, m3)
        if top > hi:
            shift = top - hi
            m0, m1, m2, m3 = m0 - shift, m1 - shift, m2 - shift, m3 - shift
        bottom = _min4(m0, m1, m2, m3)
        if bottom < lo:
            shift = lo - bottom
            m0, m1, m2, m3 = m0 + shift, m1 + shift, m2 + shift, m3 + shift
        m = (m0, m1, m2, m3)
        yaw = (y0 * tau_z, y1 * tau_z, y2 * tau_z, y3 * tau_z)
        scale = 1.0
        for mi, yi in zip(m, yaw):  # noqa: B905 - four and four
            if yi > 0:
                room = hi - mi
                room = 0.0 if room < 0.0 else room
                scale = min(scale, room / yi)
            elif yi < 0:
                room = mi - lo
                room = 0.0 if room < 0.0 else room
                scale = min(scale, room / -yi)
        return [_clip(mi + scale * yi, lo, hi) for mi, yi in zip(m, yaw)]  # noqa: B905

    def wrench(self, motor_thrusts_n: Array) -> Array:
        """[f_T, tau_x, tau_y, tau_z] (4,) produced by the motor thrusts."""
        return self.alloc @ motor_thrusts_n


class RateFrontEnd:
    """PX4's front end of a rotor-level plant (rotorpy, jsbsim): the body-rate PID for a CTBR
    command, or the torque as given for a wrench, then the quad-X mixer: a command -> four motor
    thrusts (4,), N. The native plant runs the same two parts on floats (update3, mix4)."""

    def __init__(self, gains: RateGains, params: VehicleParams) -> None:
        self.rate_ctrl = RateController(gains, params)
        self.mixer = Mixer(params)

    def reset(self) -> None:
        self.rate_ctrl.reset()

    def motor_thrusts(self, command: Command, rate_b_radps: Array, dt_s: float) -> Array:
        """The motor thrusts (4,) for a command at the body rates rate_b_radps (3,)."""
        if isinstance(command, CTBR):
            torque_sp = self.rate_ctrl.update(np.asarray(command.rate_b_radps), np.array(rate_b_radps), dt_s)
        elif isinstance(command, Wrench):
            torque_sp = np.asarray(command.torque_b_nm, dtype=float)
        else:  # pragma: no cover - the type union is closed
            raise TypeError(f"unknown command {command!r}")
        return self.mixer.mix(float(command.thrust_n), torque_sp)


class PX4LikePlant:
    """The native plant. Integrates at whatever dt_s the runner steps it (1 kHz by default).

    The step runs on Python floats: harness.core's thrust map and its inverse, dynamics and
    rk4_step written out with their operations in their order (tests/unit/test_plant.py holds
    them equal), the allocation product and the quaternion norm summed in a fixed order (numpy's
    on x86-64). With `compiled` (the default) the same operations run in C
    (harness.plants.px4_like_c: the same states bit for bit; `sampi bench plants` times both); `info()`
    says which ran (`step`)."""

    name = "px4_like"

    def __init__(self, params: VehicleParams, config: PX4LikeConfig | None = None) -> None:
        self.params = params
        self.config = config or PX4LikeConfig()
        self.rate_ctrl = RateController(self.config.rate_gains, params)
        self.mixer = Mixer(params)
        self._x = [0.0] * 13
        self._motor_cmd = [0.0] * 4  # normalized motor command t in [0, 1], after the lag
        self._lag: tuple[float, float] = (float("nan"), 0.0)  # (dt, alpha)
        c2, c1, c0 = params.thrust_map
        self._map = (float(c2), float(c1), float(c0), params.motor_thrust_min_n, params.motor_thrust_max_n)
        self._alloc_rows = tuple(tuple(float(v) for v in row) for row in self.mixer.alloc)
        jx, jy, jz = params.inertia_kgm2
        dx, dy, dz = params.drag_n_per_mps
        self._model = (params.mass_kg, params.gravity_mps2, jx, jy, jz, dx, dy, dz)
        self.step_impl = "python (compiled: false)"
        self._c: Any = None
        if self.config.compiled:
            fn, how = load_step()
            self.step_impl = "c" if fn is not None else f"python ({how})"
            if fn is not None:
                self._c = fn
                self._st = np.zeros(N_STATE)  # x (13), motor commands (4), integral (3), prev rate (3), has prev
                self._in = np.zeros(N_INPUT)
                gains = [v for axis in self.rate_ctrl._gains for v in axis]
                cols = [v for col in self.mixer._cols for v in col]
                rows = [v for row in self._alloc_rows for v in row]
                par = [*gains, *cols, self.mixer.t_min, self.mixer.t_max, *rows, *self._map, *self._model]
                self._par = np.array(par, dtype=float)
                assert self._par.shape == (N_PARAMS,)
                self._ptrs = (self._st.ctypes.data, self._in.ctypes.data, self._par.ctypes.data)

    @property
    def state(self) -> Array:
        if self._c is not None:
            return self._st[:13].copy()
        return np.array(self._x)

    @property
    def motor_thrusts_n(self) -> Array:
        cmd = self._st[13:17].copy() if self._c is not None else np.array(self._motor_cmd)
        return self.params.thrust_from_command(cmd)

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        """Start at `state` with the motors at motor_thrusts_n (4,), N (default: spun up to hover
        thrust), the rate loop cleared."""
        x = np.asarray(state, dtype=float)
        thrusts = np.full(4, self.params.hover_thrust_n / 4.0) if motor_thrusts_n is None else motor_thrusts_n
        motor_cmd = self.params.command_from_thrust(thrusts)
        if self._c is not None:  # the C step's state is its buffer alone
            self._st[:] = 0.0
            self._st[:13] = x
            self._st[13:17] = motor_cmd
            return
        self._x = x.tolist()
        self._motor_cmd = motor_cmd.tolist()
        self.rate_ctrl.reset()

    def info(self) -> dict[str, object]:
        return {"type": self.name, "vehicle": self.params.name, "step": self.step_impl}

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        if self._lag[0] != dt_s:
            self._lag = (dt_s, lag_alpha(dt_s, self.params.motor_tau_s))
        if self._c is None:
            self._step_python(dt_s, command, effect)
            return
        inp = self._in
        if isinstance(command, CTBR):
            inp[0] = 1.0
            inp[2:5] = command.rate_b_radps
        elif isinstance(command, Wrench):
            inp[0] = 0.0
            inp[2:5] = command.torque_b_nm
        else:  # pragma: no cover - the type union is closed
            raise TypeError(f"unknown command {command!r}")
        inp[1] = command.thrust_n
        inp[5] = dt_s
        inp[6] = self._lag[1]
        inp[7:10] = effect.force_b_n
        inp[10:13] = effect.torque_b_nm
        inp[13:16] = effect.air_vel_w_mps
        self._c(*self._ptrs)

    def _step_python(self, dt_s: float, command: Command, effect: Effect) -> None:
        x = self._x
        if isinstance(command, CTBR):
            sp = np.asarray(command.rate_b_radps, dtype=float).tolist()
            tau_x, tau_y, tau_z = self.rate_ctrl.update3(sp[0], sp[1], sp[2], x[10], x[11], x[12], dt_s)
        elif isinstance(command, Wrench):
            tau_x, tau_y, tau_z = np.asarray(command.torque_b_nm, dtype=float).tolist()
        else:  # pragma: no cover - the type union is closed
            raise TypeError(f"unknown command {command!r}")
        motor_sp = self.mixer.mix4(float(command.thrust_n), tau_x, tau_y, tau_z)
        self._motor_cmd, thrusts = _motors(self._motor_cmd, motor_sp, self._lag[1], self._map)
        w = _alloc4(self._alloc_rows, thrusts)
        self._x = _rk4(
            x, dt_s, w[0], w[1], w[2], w[3], self._model,
            effect.force_b_n.tolist(), effect.torque_b_nm.tolist(), effect.air_vel_w_mps.tolist(),
        )  # fmt: skip


def _alloc4(rows: tuple[tuple[float, ...], ...], t: list[float]) -> list[float]:
    """The allocation product [f_T, tau_x, tau_y, tau_z] of four motor thrusts, each row's sum in
    the order OpenBLAS's dgemv takes it on x86-64 (the even and the odd terms, then their sum),
    written out so that it is the same on every machine and in the C step."""
    t0, t1, t2, t3 = t
    return [(r[0] * t0 + r[2] * t2) + (r[1] * t1 + r[3] * t3) for r in rows]


def _motors(
    motor_cmd: list[float], motor_sp_n: list[float], alpha: float, thrust_map: tuple[float, ...]
) -> tuple[list[float], list[float]]:
    """The four lagged motor commands after one step towards their setpoints (N), and their
    thrusts (N): VehicleParams.command_from_thrust, the lag, thrust_from_command on floats, each
    clip written out as _clip."""
    c2, c1, c0, t_lo, t_hi = thrust_map
    cmds = []
    thrusts = []
    for mc, sp in zip(motor_cmd, motor_sp_n):  # noqa: B905 - four and four
        f = t_lo if t_lo > sp else sp
        f = t_hi if t_hi < f else f
        disc = c1 * c1 + 4 * c2 * (f - c0)
        disc = math.sqrt(0.0 if disc < 0.0 else disc)
        u = 2 * (f - c0) / (c1 + disc)
        u = 0.0 if u < 0.0 else u
        u = 1.0 if u > 1.0 else u
        mc = mc + alpha * (u - mc)
        cmds.append(mc)
        v = 0.0 if mc < 0.0 else mc
        v = 1.0 if v > 1.0 else v
        f = c2 * v * v + c1 * v + c0
        f = t_lo if t_lo > f else f
        thrusts.append(t_hi if t_hi < f else f)
    return cmds, thrusts


def _deriv(
    s: list[float],
    thrust: float,
    tx: float,
    ty: float,
    tz: float,
    model: tuple[float, ...],
    fd: list[float],
    td: list[float],
    air: list[float],
) -> list[float]:
    """harness.core.dynamics on floats, operation for operation."""
    m, g, jx, jy, jz, dx, dy, dz = model
    vx, vy, vz = s[3], s[4], s[5]
    rx, ry, rz = vx - air[0], vy - air[1], vz - air[2]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    fx = -dx * (r00 * rx + r10 * ry + r20 * rz)
    fy = -dy * (r01 * rx + r11 * ry + r21 * rz)
    fz = thrust - dz * (r02 * rx + r12 * ry + r22 * rz)
    fx += fd[0]
    fy += fd[1]
    fz += fd[2]
    tx += td[0]
    ty += td[1]
    tz += td[2]
    return [
        vx, vy, vz,
        (r00 * fx + r01 * fy + r02 * fz) / m,
        (r10 * fx + r11 * fy + r12 * fz) / m,
        (r20 * fx + r21 * fy + r22 * fz) / m - g,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        (tx - (wy * jz * wz - wz * jy * wy)) / jx,
        (ty - (wz * jx * wx - wx * jz * wz)) / jy,
        (tz - (wx * jy * wy - wy * jx * wx)) / jz,
    ]  # fmt: skip


def _rk4(
    x: list[float],
    dt_s: float,
    thrust: float,
    tx: float,
    ty: float,
    tz: float,
    model: tuple[float, ...],
    fd: list[float],
    td: list[float],
    air: list[float],
) -> list[float]:
    """harness.core.rk4_step on floats, operation for operation, but for the quaternion's norm:
    its squares summed in a fixed order here, where np.linalg.norm takes BLAS's dot, whose order
    depends on the CPU (the same sum on some x86-64 kernels, a few ulp off with AVX-512's FMAs)."""
    h = 0.5 * dt_s
    k1 = _deriv(x, thrust, tx, ty, tz, model, fd, td, air)
    k2 = _deriv([a + h * b for a, b in zip(x, k1)], thrust, tx, ty, tz, model, fd, td, air)  # noqa: B905
    k3 = _deriv([a + h * b for a, b in zip(x, k2)], thrust, tx, ty, tz, model, fd, td, air)  # noqa: B905
    k4 = _deriv([a + dt_s * b for a, b in zip(x, k3)], thrust, tx, ty, tz, model, fd, td, air)  # noqa: B905
    c = dt_s / 6.0
    xn = [a + c * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]  # noqa: B905
    q0, q1, q2, q3 = xn[6:10]
    n = math.sqrt(((q0 * q0 + q1 * q1) + q2 * q2) + q3 * q3)  # in order, on every machine
    xn[6:10] = [q0 / n, q1 / n, q2 / n, q3 / n]
    return xn
