"""`sampi run --view`: the flight streamed to a rerun viewer while it flies.

`--view` spawns a local viewer; `--view URL` (for example rerun+http://127.0.0.1:9876/proxy)
connects to a running viewer or a `rerun --serve-grpc` / `rerun --save FILE` proxy. The run's
own run.rrd is written at the end as always; the live stream carries the same entity paths.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.core import POS, QUAT, Array


class LiveViewError(Exception):
    """The viewer could not be spawned or connected."""


SCHEMES = ("rerun", "rerun+http", "rerun+https")


def check_target(target: str, timeout_s: float = 2.0) -> None:
    """A `--view URL` checked before anything is written or flown: one of rerun's schemes, a host,
    and something listening at the host's port (rerun connects lazily, so a viewer that is not
    there would only show as a flight streamed to nowhere). Raises LiveViewError."""
    import socket
    from urllib.parse import urlsplit

    if target == "spawn":
        return
    u = urlsplit(target)
    if u.scheme not in SCHEMES or not u.hostname:
        forms = ", ".join(f"{s}://HOST:PORT" for s in SCHEMES)
        raise LiveViewError(f"--view {target}: not a viewer URL (expected {forms}, e.g. rerun+http://127.0.0.1:9876/proxy)")
    try:
        port = u.port
    except ValueError:
        raise LiveViewError(f"--view {target}: the port is not a number in 1..65535") from None
    if port is None:
        raise LiveViewError(f"--view {target}: give the viewer's port (e.g. {u.scheme}://{u.hostname}:9876/proxy)")
    try:
        with socket.create_connection((u.hostname, port), timeout=timeout_s):
            pass
    except OSError as e:
        raise LiveViewError(f"--view {target}: no viewer answers at {u.hostname}:{port} ({e.strerror or e}); start "
                            "one (`rerun`, or `rerun --serve-grpc`) or leave --view out") from None  # fmt: skip


class LiveView:
    """Logs each control tick to a rerun recording stream connected to a viewer."""

    def __init__(self, target: str, recording_id: str, reference_w_m: Array) -> None:
        import rerun as rr

        check_target(target)
        self.rr = rr
        self.rec = rr.RecordingStream("sampi", recording_id=recording_id)
        try:
            if target == "spawn":
                self.rec.spawn(connect=True)
            else:
                self.rec.connect_grpc(target)
        except Exception as e:
            raise LiveViewError(f"--view {target}: {e}") from None
        self.rec.log("world/reference", rr.LineStrips3D([reference_w_m], colors=[[80, 160, 255]]), static=True)
        self._path: list[Array] = []

    def tick(self, t_s: float, state: Array, ref_pos_w_m: Array, error_m: float) -> None:
        rr = self.rr
        self.rec.set_time("sim_time", duration=t_s)
        q = state[QUAT]
        self.rec.log("world/vehicle", rr.Transform3D(translation=state[POS], quaternion=[q[1], q[2], q[3], q[0]]))
        self.rec.log("world/ref_point", rr.Points3D([ref_pos_w_m]))
        self.rec.log("plots/error_m", rr.Scalars(error_m))
        self._path.append(np.asarray(state[POS], dtype=float).copy())
        if len(self._path) % 10 == 0:
            self.rec.log("world/flown", rr.LineStrips3D([np.asarray(self._path)], colors=[[255, 90, 60]]))

    def finish(self, summary: dict[str, Any], t_s: Array) -> None:
        """The verdict, gate limits and disturbance windows, then flush and disconnect."""
        from harness.record.rrd import log_summary

        try:
            log_summary(self.rec, summary, t_s)
            self.rec.flush()
        finally:
            self.rec.disconnect()
