"""The records: plot axes, disturbance windows, and a synthetic log's CSV, plots and report."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from pydantic import TypeAdapter

from harness.core import NX, POS, QUAT, RATE, VEL, quat_to_rot
from harness.disturbances import active_windows
from harness.flightlog import FlightLog
from harness.record import CSV_COLUMNS, write_csv, write_plots, write_report
from harness.record.plots import MIN_SPAN_M, _shade, _span, error_axes, euler_rad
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


# --- a run's records from a synthetic log: the CSV, the plots, the report ---------------------


def _log(kind: str = "ctbr", n: int = 60) -> FlightLog:
    rng = np.random.default_rng(3)
    state = np.zeros((n, NX))
    state[:, POS] = rng.normal(size=(n, 3))
    state[:, VEL] = rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    state[:, QUAT] = q / np.linalg.norm(q, axis=1, keepdims=True)
    state[:, RATE] = rng.normal(size=(n, 3))
    return FlightLog(
        scenario="s", controller="c", plant="px4_like", seed=0, control_dt_s=0.01, t_s=np.arange(n) * 0.01,
        state=state, ref_pos_w_m=rng.normal(size=(n, 3)), ref_vel_w_mps=np.zeros((n, 3)),
        thrust_cmd_n=rng.uniform(5, 9, n), body_cmd=rng.normal(size=(n, 3)), command_kind=kind,
        motor_thrusts_n=rng.uniform(1, 3, (n, 4)), step_ms=rng.uniform(0.1, 12.0, n), planned_s=n * 0.01,
        exit_t_s=n * 0.01,
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["ctbr", "wrench"])
def test_the_csv_has_the_body_rates_and_the_command_as_the_log_has_them(tmp_path: Path, kind: str) -> None:
    log = _log(kind)
    write_csv(tmp_path / "t.csv", log)
    d = np.genfromtxt(tmp_path / "t.csv", delimiter=",", names=True)
    assert d.dtype.names == CSV_COLUMNS
    for i, axis in enumerate("xyz"):
        assert np.allclose(d[f"w{axis}_radps"], log.state[:, RATE][:, i], rtol=1e-5, atol=1e-6)
        given, empty = (f"w{axis}_cmd_radps", f"t{axis}_cmd_nm") if kind == "ctbr" else (f"t{axis}_cmd_nm",
                                                                                          f"w{axis}_cmd_radps")
        assert np.allclose(d[given], log.body_cmd[:, i], rtol=1e-5, atol=1e-6), given
        assert np.isnan(d[empty]).all(), empty  # the other kind's columns are empty
    assert np.allclose(d["thrust_n"], log.thrust_cmd_n, rtol=1e-5)


def test_the_plots_of_a_run(tmp_path: Path) -> None:
    summary = {"gates": [{"name": "mae_m", "limit": 0.5}], "disturbance_windows": []}
    ctbr = write_plots(tmp_path, _log("ctbr"), summary)
    assert {"rates.png", "attitude.png", "step_time.png", "error.png", "xy.png"} <= set(ctbr)
    assert "torques.png" not in ctbr and "torques.png" in write_plots(tmp_path, _log("wrench"), summary)


def test_the_mae_gate_is_drawn_against_the_running_mean() -> None:
    e = np.array([0.0, 4.0, 2.0, 2.0])
    fig, ax = plt.subplots()
    mean = error_axes(ax, np.arange(4.0), e, {"mae_m": 1.5})
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert np.allclose(mean, [0.0, 2.0, 2.0, 2.0]) and mean[-1] == e.mean()  # it ends at the MAE
    assert np.allclose(lines["running mean (MAE so far)"].get_ydata(), mean)
    assert "MAE gate 1.5 m" in lines
    plt.close(fig)


def test_every_disturbance_has_a_legend_entry() -> None:
    from harness.disturbances import DISTURBANCES

    kinds = list(DISTURBANCES)
    assert len(kinds) >= 6
    windows = [{"type": k, "start_s": 1.0 + i, "end_s": 9.0} for i, k in enumerate(kinds)]
    fig, ax = plt.subplots()
    _shade(ax, windows)
    labels = ax.get_legend_handles_labels()[1]
    assert [label.split(" ")[0] for label in labels] == kinds, labels
    plt.close(fig)


def test_euler_angles_of_known_attitudes() -> None:
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rpy = euler_rad(q)
    for qi, (roll, pitch, yaw) in zip(q, rpy, strict=True):  # R = Rz(yaw) Ry(pitch) Rx(roll)
        cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        assert np.allclose(rz @ ry @ rx, quat_to_rot(qi), atol=1e-9)


def _summary(**extra: object) -> dict[str, object]:
    s: dict[str, object] = {
        "scenario": "s", "controller": "sa_mppi", "plant": "px4_like", "seed": 1, "flown_s": 1.0, "duration_s": 1.0,
        "exit_message": "completed the scenario", "passed": True, "verdict": "PASS",
        "gates": [{"name": "mae_m", "value": 0.01, "limit": 0.02, "passed": True, "note": ""}],
        "step_ms": {"median": 1.0, "p99": 2.0, "max": 3.0}, "deadlines": {"period_ms": 10.0, "ticks": 100, "missed": 0},
        "controller_info": {"K": 100, "observer": True, "samples": {"ess": {"median": 9.49, "of_K": 100},
                                                                   "winner_origin": {"nominal": 0.47}}},
        "plant_info": {"vehicle": "table1", "model_vehicle": "table1"},
        "provenance": {"overrides": [{"flag": "--controller", "field": "controller", "was": {"type": "mppi"},
                                      "now": {"type": "sa_mppi"}}]},
    }  # fmt: skip
    s.update(extra)
    return s


def test_the_report_has_no_python_dicts_and_no_code_marks(tmp_path: Path) -> None:
    write_report(tmp_path, _summary(), ["xy.png"])
    for name in ("report.md", "report.html"):
        page = (tmp_path / name).read_text()
        assert "{'" not in page and "`" not in page and "{&#x27;" not in page, page
    md = (tmp_path / "report.md").read_text()
    assert "| controller samples | ess (median 9.49, of_K 100), winner_origin (nominal 0.47) |" in md, md
    assert "--controller: controller type mppi -> type sa_mppi" in md, md


def test_a_mavlink_run_has_its_flight_in_the_report(tmp_path: Path) -> None:
    mav = {"connect": "udpin://127.0.0.1:14540", "mocap": None, "landing": "landed after 2.1 s", "approach_s": 4.0,
           "start_error_m": 0.0123, "abort": None, "setpoints_sent": 720, "vehicle_t0_s": 12.0,
           "events": [{"vehicle_t_s": 8.0, "what": "offboard"}, {"vehicle_t_s": 12.0, "what": "scenario starts"}],
           "statustexts": ["Takeoff detected", "Landing | detected"]}  # fmt: skip
    write_report(tmp_path, _summary(backend="mavlink", mavlink=mav, plant="mavlink"), [])
    md = (tmp_path / "report.md").read_text()
    html = (tmp_path / "report.html").read_text()
    for part in ("## MAVLink flight", "| approach | 4 s", "| start error | 0.012 m", "| landing | landed after 2.1 s |",
                 "- t = -4.00 s (vehicle 8.00 s): offboard", "- t = +0.00 s (vehicle 12.00 s): scenario starts",
                 "## STATUSTEXTs from the vehicle", "- Takeoff detected", "- Landing | detected"):  # fmt: skip
        assert part in md, (part, md)
    assert "<h2>MAVLink flight</h2>" in html and "<li>Takeoff detected</li>" in html
    write_report(tmp_path, _summary(), [])
    assert "MAVLink" not in (tmp_path / "report.md").read_text()  # an in-process run has none
