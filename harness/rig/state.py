"""The rig's state part: what stands between the plant's truth and the state a controller reads.

Two stages, in the order a real rig has them:

    estimator   samples the truth on its grid (PX4's EKF2: every 8 ms) or at every plant step, adds
                its error (white noise; a slowly drifting position bias, a first-order Gauss-Markov
                process of stationary std bias.pos_m and time constant bias.tau_s, as a GPS
                estimate drifts), and has velocity as the estimator gives it or as finite
                differences of its noisy positions
    transport   sends the newest estimate at rate_hz (capped at max_rate_hz; only a new one: PX4's
                streams send on an update), drops a message with probability `dropout`, and
                delivers it latency_s (+ a uniform jitter in [0, jitter_s]) later, in order

The controller reads the newest delivered message: its stamp (the estimator's sample time) and
its state. Time is integer microseconds inside (8 ms grids and 1 ms plant steps stay exact);
every random draw comes from the generator it is built with (a run stays a pure function of
scenario, seed and code). Shapes: x (13,) as harness.core.state.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field

from harness.core import POS, QUAT, RATE, VEL, Array, StrictModel, quat_mul


class StateNoise(StrictModel):
    """White noise on each sample (standard deviations)."""

    pos_m: float = Field(0.0, ge=0)
    vel_mps: float = Field(0.0, ge=0)
    att_rad: float = Field(0.0, ge=0, description="per axis, a small rotation applied to the attitude")
    rate_radps: float = Field(0.0, ge=0)


class StateBias(StrictModel):
    """A slowly drifting position error: first-order Gauss-Markov, stationary std pos_m per axis,
    time constant tau_s (0: a constant error drawn once at the start)."""

    pos_m: float = Field(0.0, ge=0)
    tau_s: float = Field(0.0, ge=0)


class StateConfig(StrictModel):
    """The state a controller reads: sampled, noisy, late (all zero: the truth at every step)."""

    rate_hz: float = Field(0.0, ge=0, description="messages per second (0: every plant step)")
    latency_s: float = Field(0.0, ge=0, le=1.0)
    jitter_s: float = Field(0.0, ge=0, le=1.0)
    dropout: float = Field(0.0, ge=0, lt=1.0, description="the probability that a message is lost")
    noise: StateNoise = Field(default_factory=StateNoise)
    velocity: Literal["estimator", "finite_difference"] = Field(
        "estimator", description="the estimator's velocity, or finite differences of the noisy positions"
    )
    grid_s: float = Field(0.0, ge=0, le=1.0, description="the estimator's sample grid (PX4's EKF2: 0.008 s)")
    max_rate_hz: float = Field(0.0, ge=0, description="a cap on rate_hz (PX4's ODOMETRY: 125 Hz; 0: none)")
    bias: StateBias = Field(default_factory=StateBias)

    @property
    def ideal(self) -> bool:
        return self == StateConfig()


def _small_rotation(v: Array) -> Array:
    """The unit quaternion (4,) of the rotation vector v (3,), rad."""
    a = float(np.linalg.norm(v))
    if a < 1e-12:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]]) / math.sqrt(1.0 + 0.25 * a * a)
    s = math.sin(0.5 * a) / a
    return np.array([math.cos(0.5 * a), s * v[0], s * v[1], s * v[2]])


class Estimator:
    """The truth sampled on the grid with the estimator's error: `push(t_us, x)` every plant step;
    `latest` is (stamp_us, x_est) of the newest sample, or None before the first."""

    def __init__(self, cfg: StateConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self.grid_us = round(cfg.grid_s * 1e6)
        self.latest: tuple[int, Array] | None = None
        self._bias = np.zeros(3)
        if cfg.bias.pos_m > 0 and cfg.bias.tau_s == 0:
            self._bias = rng.normal(0.0, cfg.bias.pos_m, 3)
        self._bias_t_us: int | None = None
        self._prev: tuple[int, Array] | None = None  # the previous noisy position (finite differences)

    def push(self, t_us: int, x_true: Array) -> bool:
        """The truth at t_us; True when it made a new sample."""
        if self.grid_us > 0:
            stamp = t_us - t_us % self.grid_us
            if self.latest is not None and stamp <= self.latest[0]:
                return False
        else:
            stamp = t_us
        self.latest = (stamp, self._measure(stamp, x_true))
        return True

    def _measure(self, t_us: int, x_true: Array) -> Array:
        cfg, rng = self.cfg, self.rng
        x = np.array(x_true, dtype=float)
        n = cfg.noise
        if cfg.bias.pos_m > 0 and cfg.bias.tau_s > 0:
            if self._bias_t_us is None:
                self._bias = rng.normal(0.0, cfg.bias.pos_m, 3)
            else:
                a = math.exp(-(t_us - self._bias_t_us) * 1e-6 / cfg.bias.tau_s)
                self._bias = a * self._bias + rng.normal(0.0, cfg.bias.pos_m * math.sqrt(1.0 - a * a), 3)
            self._bias_t_us = t_us
        if n.pos_m > 0 or cfg.bias.pos_m > 0:
            x[POS] += self._bias + (rng.normal(0.0, n.pos_m, 3) if n.pos_m > 0 else 0.0)
        if cfg.velocity == "finite_difference":
            prev = self._prev
            self._prev = (t_us, x[POS].copy())
            x[VEL] = 0.0 if prev is None or t_us <= prev[0] else (x[POS] - prev[1]) / ((t_us - prev[0]) * 1e-6)
        elif n.vel_mps > 0:
            x[VEL] += rng.normal(0.0, n.vel_mps, 3)
        if n.att_rad > 0:
            q = quat_mul(np.asarray(x[QUAT]), _small_rotation(rng.normal(0.0, n.att_rad, 3)))
            x[QUAT] = q / np.linalg.norm(q)
        if n.rate_radps > 0:
            x[RATE] += rng.normal(0.0, n.rate_radps, 3)
        return x


@dataclass(frozen=True)
class Seen:
    """A delivered state: the estimator's stamp, when it arrived, and the state."""

    stamp_us: int
    arrival_us: int
    x: Array


class StateSource:
    """The estimator and the transport of StateConfig. `push(t_us, x_true)` every plant step;
    `read(t_us)` the newest state delivered by t_us (None before the first arrives)."""

    def __init__(self, cfg: StateConfig, rng: np.random.Generator, plant_dt_us: int) -> None:
        self.cfg, self.rng = cfg, rng
        self.estimator = Estimator(cfg, rng)
        rate = cfg.rate_hz if cfg.max_rate_hz <= 0 else min(cfg.rate_hz or math.inf, cfg.max_rate_hz)
        self.period_us = 0.0 if not math.isfinite(rate) or rate <= 0 else 1e6 / rate  # exact: no drift
        self.plant_dt_us = plant_dt_us
        self.latency_us = round(cfg.latency_s * 1e6)
        self.jitter_us = round(cfg.jitter_s * 1e6)
        # the messages' schedule: every period from a seeded phase (a mocap or a stream is not in
        # step with the control ticks), so the age of the state read at a tick is uniform over a period
        self._next_send = float(rng.uniform(0.0, self.period_us)) if self.period_us else 0.0
        self._sent_stamp = -1
        self._in_flight: deque[Seen] = deque()
        self._last_arrival = -1
        self.newest: Seen | None = None
        self.sent = 0
        self.dropped = 0

    def push(self, t_us: int, x_true: Array) -> None:
        on_grid = self.estimator.grid_us > 0
        if on_grid:  # the estimator runs on its own grid whether or not a message goes
            self.estimator.push(t_us, x_true)
        if t_us < self._next_send:
            return
        if not on_grid:  # no grid: a sample of the truth for each message (none drawn between)
            self.estimator.push(t_us, x_true)
        while self.period_us and self._next_send <= t_us:  # anchored: the mean rate is rate_hz
            self._next_send += self.period_us
        latest = self.estimator.latest
        if latest is None or latest[0] <= self._sent_stamp:
            return
        self._sent_stamp = latest[0]
        self.sent += 1
        if self.cfg.dropout > 0 and self.rng.random() < self.cfg.dropout:
            self.dropped += 1
            return
        delay = self.latency_us + (int(self.rng.integers(0, self.jitter_us + 1)) if self.jitter_us else 0)
        arrival = max(t_us + delay, self._last_arrival)  # a link delivers in order
        self._last_arrival = arrival
        self._in_flight.append(Seen(latest[0], arrival, latest[1]))

    def read(self, t_us: int) -> Seen | None:
        q = self._in_flight
        while q and q[0].arrival_us <= t_us:
            self.newest = q.popleft()
        return self.newest
