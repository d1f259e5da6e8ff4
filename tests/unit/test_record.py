"""Pure parts of the records: plot axes, disturbance windows."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from pydantic import TypeAdapter

from harness.disturbances import active_windows
from harness.record.plots import MIN_SPAN_M, _span
from harness.scenario import DisturbanceConfig


def test_a_tiny_path_is_not_blown_up_into_a_fake_one() -> None:
    fig, ax = plt.subplots()
    _span(ax, "x", [0.0, 1e-18, -3e-18])
    lo, hi = ax.get_xlim()
    assert hi - lo >= MIN_SPAN_M and lo < 0.0 < hi
    _span(ax, "y", [0.0, 2.0])  # a real span is kept
    lo, hi = ax.get_ylim()
    assert lo <= 0.0 and hi >= 2.0 and hi - lo < 2.5
    plt.close(fig)


def test_disturbance_windows() -> None:
    ta: TypeAdapter[object] = TypeAdapter(DisturbanceConfig)
    cfgs = [
        ta.validate_python({"type": "fan_gust", "pos_w_m": [0, 0, 1], "dir_w": [1, 0, 0], "on_s": [[3, 9], [11, 20]]}),
        ta.validate_python({"type": "wind", "vel_w_mps": [1, 0, 0], "start_s": 2.0}),
        ta.validate_python({"type": "body_force", "start_s": 15.0}),
    ]
    w = active_windows(cfgs, 12.0)  # type: ignore[arg-type]
    assert [(x["type"], x["start_s"], x["end_s"]) for x in w] == [
        ("fan_gust", 3, 9), ("fan_gust", 11, 12.0), ("wind", 2.0, 12.0)
    ]
