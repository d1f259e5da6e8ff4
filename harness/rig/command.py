"""The rig's command part: when the controller's command acts on the vehicle, and how.

    compute_s      the control step's own time (a number in simulated time: a run stays a pure
                   function of scenario, seed and code; the paper's Jetson: 3 ms)
    latency_s      the link to the autopilot and its scheduling, + a uniform jitter in [0, jitter_s]
    rate_lowpass_hz  a first-order low-pass on the commanded body rates before they are sent (the
                   paper's 30 Hz "to reduce sampling-induced chatter"), run at the control rate

A command issued at t acts from t + compute_s + latency_s + jitter on, until the next one acts
(in order: a late one never overtakes). Before the first acts, the vehicle flies the hover
command it held at the start point (what an approach leaves it with).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pydantic import Field

from harness.core import CTBR, Command, StrictModel, lowpass_alpha


class CommandConfig(StrictModel):
    """When a command acts (all zero: at once, as issued)."""

    compute_s: float = Field(0.0, ge=0, le=1.0, description="the control step's own time (simulated: a number)")
    latency_s: float = Field(0.0, ge=0, le=1.0, description="the link and the autopilot's scheduling")
    jitter_s: float = Field(0.0, ge=0, le=1.0, description="a uniform extra delay in [0, jitter_s]")
    rate_lowpass_hz: float | None = Field(None, gt=0, description="a low-pass on the commanded body rates")

    @property
    def ideal(self) -> bool:
        return self == CommandConfig()


class CommandPath:
    """issue(t_us, cmd) at each control tick; active(t_us) at each plant step: the command acting."""

    def __init__(self, cfg: CommandConfig, rng: np.random.Generator, control_dt_s: float, hover: Command) -> None:
        self.cfg, self.rng = cfg, rng
        self.delay_us = round((cfg.compute_s + cfg.latency_s) * 1e6)
        self.jitter_us = round(cfg.jitter_s * 1e6)
        self.alpha = lowpass_alpha(control_dt_s, cfg.rate_lowpass_hz)
        self._queue: deque[tuple[int, Command]] = deque()
        self._acting: Command = hover
        self._last_act_us = -1
        self._filtered: np.ndarray | None = None
        self.issued = 0
        self.delays_us: list[int] = []  # each command's issue-to-act delay (the record's statistics)

    def issue(self, t_us: int, cmd: Command) -> None:
        if self.cfg.rate_lowpass_hz is not None and isinstance(cmd, CTBR):
            rates = np.asarray(cmd.rate_b_radps, dtype=float)
            f = rates.copy() if self._filtered is None else self._filtered + self.alpha * (rates - self._filtered)
            self._filtered = f
            cmd = CTBR(cmd.thrust_n, f.copy())
        jitter = int(self.rng.integers(0, self.jitter_us + 1)) if self.jitter_us else 0
        act = max(t_us + self.delay_us + jitter, self._last_act_us)
        self._last_act_us = act
        self.delays_us.append(act - t_us)
        self._queue.append((act, cmd))
        self.issued += 1

    def active(self, t_us: int) -> Command:
        q = self._queue
        while q and q[0][0] <= t_us:
            self._acting = q.popleft()[1]
        return self._acting

    def info(self) -> dict[str, object]:
        d = np.asarray(self.delays_us, dtype=float) * 1e-3
        stats = {"median": float(np.median(d)), "max": float(d.max())} if d.size else {"median": math.nan}
        return {**self.cfg.model_dump(), "issued": self.issued, "issue_to_act_ms": stats}
