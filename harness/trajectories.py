"""Reference trajectories with analytic position, velocity and acceleration (world ENU, metres).

Every moving shape is a planar curve c(s) at a fixed altitude, flown in phase time s(t). The
phase time ramps the speed up smoothly from rest over `ramp_s` so that a flight starts in hover
with zero reference velocity and acceleration:

    u = t / ramp_s,  s'(t) = 3u^2 - 2u^3 (u < 1), 1 after;   s(t) = ramp_s (u^3 - u^4 / 2) (u < 1),
    s(t) = t - ramp_s / 2 after.
    p = c(s),  v = c'(s) s',  a = c''(s) s'^2 + c'(s) s''.

With w = 2 pi / period_s and centre (cx, cy):

- hover:       c = (x, y) fixed.
- circle:      c(s) = centre + R (cos ws, sin ws).
- lemniscate:  (of Gerono) c(s) = centre + A (sin ws, sin ws cos ws).
- star:        a five-pointed hypotrochoid with rolling radius r = size / (4 + k) and pen
               distance d = k r (0 < k < 1; k -> 1 sharpens the points into cusps):
               c(s) = centre + (4r cos ws + d cos 4ws, 4r sin ws - d sin 4ws).
               Its five tips (radius size_m) are where the speed drops to 4 w r (1 - k) and the
               curvature peaks: the aggressive case.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from harness.core import Array, RefWindow, Registry, StrictModel, Trajectory


class _Config(StrictModel):
    altitude_m: float = Field(1.0, gt=0)
    center_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0


class _Moving(_Config):
    period_s: float = Field(6.0, gt=0)
    ramp_s: float = Field(1.0, ge=0, description="speed ramp-up from rest at the start")


class HoverConfig(_Config):
    type: Literal["hover"]


class CircleConfig(_Moving):
    type: Literal["circle"]
    radius_m: float = Field(1.0, gt=0)


class LemniscateConfig(_Moving):
    type: Literal["lemniscate"]
    size_m: float = Field(1.5, gt=0, description="half-width A of the figure eight")


class StarConfig(_Moving):
    type: Literal["star"]
    size_m: float = Field(1.5, gt=0, description="radius of the five tips")
    sharpness: float = Field(0.6, gt=0, lt=1, description="k = d / r of the hypotrochoid")


def phase_time(t_s: float, ramp_s: float) -> tuple[float, float, float]:
    """(s, s', s'') of the smooth speed ramp (see the module docstring)."""
    s, sd, sdd = phase_times(np.array([t_s], dtype=float), ramp_s)
    return float(s[0]), float(sd[0]), float(sdd[0])


def phase_times(t_s: Array, ramp_s: float) -> tuple[Array, Array, Array]:
    """phase_time at every time of t_s (M,): s, s', s'' (M,) each. The ramp's points (few: the
    first ramp_s of a flight) are evaluated one by one, with Python's powers."""
    t = np.asarray(t_s, dtype=float)
    s = np.where(t <= 0.0, t, t - 0.5 * ramp_s)
    sd = np.where(t <= 0.0, 0.0 if ramp_s > 0 else 1.0, 1.0)
    sdd = np.zeros_like(t)
    if ramp_s > 0.0:
        for i in np.flatnonzero((t > 0.0) & (t < ramp_s)):
            u = float(t[i]) / ramp_s
            s[i] = ramp_s * (u**3 - 0.5 * u**4)
            sd[i] = 3 * u**2 - 2 * u**3
            sdd[i] = (6 * u - 6 * u**2) / ramp_s
    return s, sd, sdd


Curves = tuple[tuple[Array, Array], tuple[Array, Array], tuple[Array, Array]]


class _FixedAltitude:
    """A path in the horizontal plane at a fixed altitude and yaw: the centre, the altitude, the
    single-time lookups from window(), which a subclass defines."""

    def __init__(self, cfg: _Config) -> None:
        self.cx, self.cy = cfg.center_m
        self.altitude_m = cfg.altitude_m
        self.yaw = cfg.yaw_rad

    def window(self, t_s: Array) -> tuple[Array, Array, Array, Array]:
        """Positions, velocities, accelerations (M, 3) and yaws (M,) at the times t_s (M,)."""
        raise NotImplementedError

    def pos_vel_acc(self, t_s: float) -> tuple[Array, Array, Array]:
        pos, vel, acc, _ = self.window(np.array([t_s], dtype=float))
        return pos[0], vel[0], acc[0]

    def yaw_rad(self, t_s: float) -> float:
        return self.yaw


class _Planar(_FixedAltitude):
    """A planar curve c(s) and its derivatives, flown at a fixed altitude in phase time."""

    def __init__(self, cfg: _Config, ramp_s: float) -> None:
        super().__init__(cfg)
        self.ramp_s = ramp_s

    def curves(self, s: Array) -> Curves:
        """c(s), c'(s), c''(s) relative to the centre at the phases s (M,): ((x, y), (x', y'),
        (x'', y'')), each (M,)."""
        raise NotImplementedError

    def curve(self, s: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """c(s), c'(s), c''(s) relative to the centre."""
        (x, y), (dx, dy), (ddx, ddy) = self.curves(np.array([s], dtype=float))
        return (float(x[0]), float(y[0])), (float(dx[0]), float(dy[0])), (float(ddx[0]), float(ddy[0]))

    def window(self, t_s: Array) -> tuple[Array, Array, Array, Array]:
        """Positions, velocities, accelerations (M, 3) and yaws (M,) at the times t_s (M,)."""
        s, sd, sdd = phase_times(t_s, self.ramp_s)
        (x, y), (dx, dy), (ddx, ddy) = self.curves(s)
        m = len(s)
        pos = np.empty((m, 3))
        vel = np.zeros((m, 3))
        acc = np.zeros((m, 3))
        pos[:, 0] = self.cx + x
        pos[:, 1] = self.cy + y
        pos[:, 2] = self.altitude_m
        vel[:, 0] = dx * sd
        vel[:, 1] = dy * sd
        acc[:, 0] = ddx * sd * sd + dx * sdd
        acc[:, 1] = ddy * sd * sd + dy * sdd
        return pos, vel, acc, np.full(m, float(self.yaw))


class Hover(_Planar):
    def __init__(self, cfg: HoverConfig) -> None:
        super().__init__(cfg, 0.0)

    def curves(self, s: Array) -> Curves:
        z = np.zeros_like(s)
        return (z, z), (z, z), (z, z)


class Circle(_Planar):
    def __init__(self, cfg: CircleConfig) -> None:
        super().__init__(cfg, cfg.ramp_s)
        self.r = cfg.radius_m
        self.w = 2 * math.pi / cfg.period_s

    def curves(self, s: Array) -> Curves:
        r, w = self.r, self.w
        c, sn = np.cos(w * s), np.sin(w * s)
        return (r * c, r * sn), (-r * w * sn, r * w * c), (-r * w * w * c, -r * w * w * sn)


class Lemniscate(_Planar):
    def __init__(self, cfg: LemniscateConfig) -> None:
        super().__init__(cfg, cfg.ramp_s)
        self.a = cfg.size_m
        self.w = 2 * math.pi / cfg.period_s

    def curves(self, s: Array) -> Curves:
        a, w = self.a, self.w
        sn, c = np.sin(w * s), np.cos(w * s)
        s2, c2 = np.sin(2 * w * s), np.cos(2 * w * s)
        # y = A sin cos = (A/2) sin 2ws
        return (a * sn, 0.5 * a * s2), (a * w * c, a * w * c2), (-a * w * w * sn, -2 * a * w * w * s2)


class Star(_Planar):
    def __init__(self, cfg: StarConfig) -> None:
        super().__init__(cfg, cfg.ramp_s)
        self.r = cfg.size_m / (4.0 + cfg.sharpness)
        self.d = cfg.sharpness * self.r
        self.w = 2 * math.pi / cfg.period_s

    def curves(self, s: Array) -> Curves:
        r, d, w = self.r, self.d, self.w
        c1, s1 = np.cos(w * s), np.sin(w * s)
        c4, s4 = np.cos(4 * w * s), np.sin(4 * w * s)
        pos = (4 * r * c1 + d * c4, 4 * r * s1 - d * s4)
        vel = (-4 * r * w * s1 - 4 * d * w * s4, 4 * r * w * c1 - 4 * d * w * c4)
        acc = (-4 * r * w * w * c1 - 16 * d * w * w * c4, -4 * r * w * w * s1 + 16 * d * w * w * s4)
        return pos, vel, acc


class SharpStarConfig(_Config):
    type: Literal["sharp_star"]
    size_m: float = Field(1.5, gt=0, description="radius of the five tips")
    inner_ratio: float = Field(
        0.381966, gt=0, lt=1, description="inner vertex radius / size_m (0.382: a regular pentagram's outline)"
    )
    period_s: float = Field(10.0, gt=0, description="one lap of the ten edges")


class SharpStar(_FixedAltitude):
    """The paper's sharp five-pointed star: the ten-edge outline of a pentagram (tips at size_m,
    inner vertices at inner_ratio size_m), one edge every period_s / 10, each flown with a
    minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5, so the vehicle comes to rest at every
    corner (a true corner cannot be flown at speed). Peak speed 1.875 L / T and acceleration
    5.774 L / T^2 on an edge of length L flown in T = period_s / 10: for the defaults (L = 1.09 m,
    T = 1 s) 2.04 m/s and 6.29 m/s^2, against the smooth `star`'s 1.6 m/s. Starts at rest on the
    first tip (on +y of the centre)."""

    def __init__(self, cfg: SharpStarConfig) -> None:
        angles = np.pi / 2 + np.arange(11) * np.pi / 5
        radii = np.where(np.arange(11) % 2 == 0, cfg.size_m, cfg.size_m * cfg.inner_ratio)
        self.vertices = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])  # (11, 2), closed
        self.seg_s = cfg.period_s / 10.0
        super().__init__(cfg)

    def window(self, t_s: Array) -> tuple[Array, Array, Array, Array]:
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        k = np.floor(t / self.seg_s).astype(int)
        u = t / self.seg_s - k
        j = k % 10
        a, b = self.vertices[j], self.vertices[j + 1]
        d = b - a  # (M, 2)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        sd = 30 * u * u * (1 - u) ** 2 / self.seg_s
        sdd = 60 * u * (1 - u) * (1 - 2 * u) / self.seg_s**2
        m = len(t)
        pos = np.empty((m, 3))
        vel = np.zeros((m, 3))
        acc = np.zeros((m, 3))
        pos[:, 0] = self.cx + a[:, 0] + d[:, 0] * s
        pos[:, 1] = self.cy + a[:, 1] + d[:, 1] * s
        pos[:, 2] = self.altitude_m
        vel[:, :2] = d * sd[:, None]
        acc[:, :2] = d * sdd[:, None]
        return pos, vel, acc, np.full(m, float(self.yaw))


def peaks(traj: Trajectory, duration_s: float, dt_s: float = 0.01) -> dict[str, float]:
    """Peak reference speed (m/s) and acceleration (m/s^2) over [0, duration_s], sampled."""
    w = ref_window(traj, 0.0, max(1, round(duration_s / dt_s)), dt_s)
    return {
        "speed_mps": float(np.linalg.norm(w.vel_w_mps, axis=1).max()),
        "acc_mps2": float(np.linalg.norm(w.acc_w_mps2, axis=1).max()),
    }


TRAJECTORIES: Registry[Trajectory] = Registry("trajectory", group="sampi.trajectories")
TRAJECTORIES.register("hover", HoverConfig, Hover, summary="hold a point")
TRAJECTORIES.register("circle", CircleConfig, Circle, summary="circle of radius_m")
TRAJECTORIES.register("lemniscate", LemniscateConfig, Lemniscate, summary="figure eight of half-width size_m")
TRAJECTORIES.register("star", StarConfig, Star, summary="five-pointed hypotrochoid, tips at size_m")
TRAJECTORIES.register("sharp_star", SharpStarConfig, SharpStar, summary="pentagram outline, rest at each corner")


def make_trajectory(cfg: BaseModel) -> Trajectory:
    return TRAJECTORIES[cfg.type].build(cfg)  # type: ignore[attr-defined]


def ref_window(traj: Trajectory, t_s: float, steps: int, dt_s: float) -> RefWindow:
    """The reference at t_s and `steps` points after it, dt_s apart. Shapes (N+1, 3). In one
    vectorized evaluation for the planar shapes (their `window`), point by point otherwise."""
    ts = t_s + dt_s * np.arange(steps + 1, dtype=np.float64)
    window = getattr(traj, "window", None)
    if window is not None:
        pos, vel, acc, yaw = window(ts)
        return RefWindow(t_s=ts, pos_w_m=pos, vel_w_mps=vel, acc_w_mps2=acc, yaw_rad=yaw)
    pva = [traj.pos_vel_acc(float(t)) for t in ts]
    return RefWindow(
        t_s=ts,
        pos_w_m=np.array([p for p, _, _ in pva]),
        vel_w_mps=np.array([v for _, v, _ in pva]),
        acc_w_mps2=np.array([a for _, _, a in pva]),
        yaw_rad=np.array([traj.yaw_rad(float(t)) for t in ts]),
    )
