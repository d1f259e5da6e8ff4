"""Real flights in and out: PX4 logs (ULog) as the harness's flight log, and sampi runs as ULogs.

    LOG.ulg[.xz] -> ulog_reader (pyulog; the `logs` extra) -> series (the log's signals in ENU/FLU,
    each at its own timestamps; harness.mavlink.frames does every NED/FRD conversion)
    -> judge (a FlightLog on a uniform grid: the same metrics, gates and records as `sampi run`)
    -> replay (the logged setpoints through a plant's rate loop, open loop, window by window)
    -> fit (least squares: hover thrust, thrust map scale or mass, drag, motor and rate-loop time
       constants) ; a run folder -> series -> export (ulog_writer: PX4's topics, no pyulog needed)

`commands` is what the CLI calls. Everything that can go wrong with the input raises LogError,
one line for the user (exit 2).
"""

from __future__ import annotations


class LogError(Exception):
    """A log or run folder that cannot be used as asked (missing, truncated, corrupt, lacking the
    messages a command needs), or the `logs` extra missing: one line, exit 2."""


__all__ = ["LogError"]
