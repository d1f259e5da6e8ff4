"""The logs commands on real PX4 logs (../shared/data/ulog, or SAMPI_ULOG_DIR; those tests skip,
with the reason, where the folder is absent): the parsed trajectory and its frames against the
log's own values, a replay of a SITL log, fits that recover known parameters (the SIH vehicle's
from its SITL logs); and on a run folder flown here: a mismatched plant's parameters fitted, the
export read back, compare with a log."""

from __future__ import annotations

import json
import lzma
import math
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli import app

ROOT = Path(__file__).resolve().parents[2]
ULOG_DIR = Path(os.environ.get("SAMPI_ULOG_DIR") or ROOT.parent / "shared" / "data" / "ulog")
pyulog = pytest.importorskip("pyulog", reason="the logs extra (pyulog) is not installed")
needs_logs = pytest.mark.skipif(not ULOG_DIR.is_dir(), reason=f"no PX4 logs at {ULOG_DIR} (set SAMPI_ULOG_DIR)")

from harness.logs.fit import fit_vehicle  # noqa: E402
from harness.logs.judge import JudgeOptions, choose_segment, judge_series  # noqa: E402
from harness.logs.series import LogSeries, series_from_ulog  # noqa: E402
from harness.scenario_io import load_vehicle  # noqa: E402

PID = "sitl_sih_px4_pid_circle.ulg.xz"
MPPI = "sitl_sih_mppi_circle_ground_contact.ulg.xz"
runner = CliRunner()


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def _raw(name: str, topics: list[str]) -> pyulog.ULog:
    return pyulog.ULog(lzma.open(ULOG_DIR / name), topics)


@pytest.fixture(scope="module")
def pid() -> LogSeries:
    return series_from_ulog(ULOG_DIR / PID)


@needs_logs
def test_positions_and_frames_against_the_log(pid: LogSeries) -> None:
    """At chosen samples, our ENU position is the log's NED one swapped and negated; the attitude
    turns body z up in hover and gives the log's own heading; the velocity integrates to the
    position change (the frames of v and p agree)."""
    u = _raw(PID, ["vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth"])
    g = u.get_dataset("vehicle_local_position_groundtruth").data
    t = (g["timestamp_sample"].astype(np.int64) - u.start_timestamp) * 1e-6
    for i in (100, 1000, 2000):
        p = pid.pos_w_m.interp(t[i : i + 1])[0]
        assert np.allclose(p, [g["y"][i], g["x"][i], -g["z"][i]], atol=1e-6)
    seg = choose_segment(pid, "auto")
    ts = np.linspace(seg.t0_s + 3, seg.t1_s - 1, 200)
    q = pid.q_wb.quat_interp(ts)
    from harness.core import quat_to_rot

    up = np.array([quat_to_rot(x)[2, 2] for x in q])
    assert up.min() > 0.9  # body z (FLU) points up in flight
    a = u.get_dataset("vehicle_attitude_groundtruth").data
    ta = (a["timestamp_sample"].astype(np.int64) - u.start_timestamp) * 1e-6
    i = int(np.searchsorted(ta, seg.t0_s + 10))
    qn = np.array([a[f"q[{k}]"][i] for k in range(4)], dtype=float)
    yaw_ned = math.atan2(2 * (qn[0] * qn[3] + qn[1] * qn[2]), 1 - 2 * (qn[2] ** 2 + qn[3] ** 2))
    r = quat_to_rot(pid.q_wb.quat_interp(ta[i : i + 1])[0])
    yaw_enu = math.atan2(r[1, 0], r[0, 0])
    assert abs(math.remainder(yaw_enu - (math.pi / 2 - yaw_ned), 2 * math.pi)) < 1e-5
    t1 = np.linspace(seg.t0_s + 5, seg.t0_s + 6, 501)
    integral = np.trapezoid(pid.vel_w_mps.interp(t1), t1, axis=0)
    assert np.allclose(integral, pid.pos_w_m.interp(t1[-1:])[0] - pid.pos_w_m.interp(t1[:1])[0], atol=5e-3)


@needs_logs
def test_an_old_log_reads_with_its_old_topic_names() -> None:
    """sample.ulg (2017: actuator_controls_0, vehicle_attitude.rollspeed, actuator_outputs in PWM):
    the position against the log's, the rates from vehicle_attitude, the thrust from
    actuator_controls_0; it has no position setpoint, and `sampi log` says so (exit 2)."""
    s = series_from_ulog(ULOG_DIR / "sample.ulg.xz")
    u = _raw("sample.ulg.xz", ["vehicle_local_position", "vehicle_attitude"])
    lp = u.get_dataset("vehicle_local_position").data
    i = 300
    t = (int(lp["timestamp"][i]) - u.start_timestamp) * 1e-6
    assert np.allclose(s.pos_w_m.interp(np.array([t]))[0], [lp["y"][i], lp["x"][i], -lp["z"][i]], atol=1e-6)
    assert s.rate_b_radps is not None and s.rate_b_radps.source.startswith("vehicle_attitude rollspeed")
    assert s.thrust_sp_norm is not None and s.thrust_sp_norm.source == "actuator_controls_0 control[3]"
    assert "position setpoint" in s.missing
    code, text = _run("log", str(ULOG_DIR / "sample.ulg.xz"), "--out", "/nonexistent-never-written")
    assert code == 2 and "no position setpoint" in text and "Traceback" not in text


@needs_logs
def test_hover_thrust_against_the_logs_estimate_and_mpc_thr_hover(pid: LogSeries) -> None:
    """MPC_THR_HOVER is 0.5 at boot and 0.4903 from the preflight on (a mid-log change, read at
    flight time); the fitted hover thrust agrees with it and with hover_thrust_estimate to 0.01."""
    seg = choose_segment(pid, "auto")
    assert pid.param_at("MPC_THR_HOVER", 0.0) == 0.5
    at_flight = pid.param_at("MPC_THR_HOVER", seg.t0_s)
    assert at_flight is not None and abs(at_flight - 0.4903) < 1e-4
    res = fit_vehicle(pid, load_vehicle("px4_sih"), "test", True, "thrust_map", check=False)
    hover = res.estimates["hover_thrust"].value
    log_estimate = float(np.median(pid.hover_thrust.v[:, 0][(pid.hover_thrust.t_s > seg.t0_s)]))  # type: ignore[union-attr]
    assert hover is not None and abs(hover - at_flight) < 0.01 and abs(hover - log_estimate) < 0.01


@needs_logs
def test_the_sih_mass_from_its_sitl_log(pid: LogSeries) -> None:
    """With the SIH's thrust map (px4_sih: 5 N a rotor), the mass is SIH_MASS within 10 % (and the
    drag SIH_KDV); without a thrust map the mass is not identifiable, and the command says so."""
    u = pid.ulog
    assert u is not None
    res = fit_vehicle(pid, load_vehicle("px4_sih"), "test", True, "thrust_map", check=False)
    m = res.estimates["mass_kg"]
    assert m.value is not None and abs(m.value - u.initial_params["SIH_MASS"]) < 0.1 * u.initial_params["SIH_MASS"]
    for axis in "xyz":
        d = res.estimates[f"drag_{axis}"].value
        assert d is not None and abs(d - u.initial_params["SIH_KDV"]) < 0.1 * u.initial_params["SIH_KDV"]
    blind = fit_vehicle(pid, load_vehicle("table1"), "test", False, "thrust_map", check=False)
    assert blind.estimates["mass_kg"].value is None and "thrust map" in blind.estimates["mass_kg"].note


@needs_logs
def test_a_replay_of_a_sitl_log(pid: LogSeries) -> None:
    """The logged setpoints through px4_like: with the SIH's vehicle it beats constant velocity in
    0.5 s and 1 s windows; with table1's thrust map (a third weaker per command) it does not."""
    from harness.logs.judge import Segment
    from harness.logs.replay import replay

    seg = choose_segment(pid, "auto")
    part = Segment("window", seg.t0_s + 8, seg.t0_s + 14)
    sih = replay(pid, "px4_like", load_vehicle("px4_sih"), part)
    for length in (0.5, 1.0):
        s = sih.stats(length)
        assert s["windows"] >= 15 and s["beats_constant_velocity"], s
    assert sih.stats(1.0)["pos_err_m_median"] < 0.1
    assert not replay(pid, "px4_like", load_vehicle("table1"), part, lengths_s=(1.0,)).stats(1.0)[
        "beats_constant_velocity"]  # fmt: skip


@needs_logs
def test_a_replay_through_rotorpy(pid: LogSeries) -> None:
    """RotorPy's aerodynamics (where its extra is installed) predict the SIH vehicle too: two 0.5 s
    windows beat constant velocity."""
    pytest.importorskip("rotorpy", reason="the rotorpy extra is not installed")
    from harness.logs.judge import Segment
    from harness.logs.replay import replay

    seg = choose_segment(pid, "auto")
    r = replay(pid, "rotorpy", load_vehicle("px4_sih"), Segment("window", seg.t0_s + 10, seg.t0_s + 11.5),
               lengths_s=(0.5,), step_s=0.5)  # fmt: skip
    s = r.stats(0.5)
    assert s["windows"] >= 2 and s["beats_constant_velocity"], s


@needs_logs
def test_the_ground_contact_is_seen_on_the_truth_not_on_the_estimate(tmp_path: Path) -> None:
    """The MPPI flight touched the ground in truth while EKF2's estimate stayed up: judged on the
    truth `sampi log` says GROUND and exits 1; judged on the estimate the crash is not seen."""
    args = ["log", str(ULOG_DIR / MPPI), "--scenario", str(ROOT / "scenarios" / "circle_nominal.yaml"),
            "--ref-offset", "4.83", "--ref-speed", "0.55"]  # fmt: skip
    code, text = _run(*args, "--out", str(tmp_path / "truth"))
    s = json.loads((tmp_path / "truth" / "summary.json").read_text())
    assert code == 1 and s["exit_status"] == "ground" and s["log"]["state"].startswith("ground truth"), text
    for name in ("trajectory.csv", "run.rrd", "report.md", "report.html", "xy.png", "error.png"):
        assert (tmp_path / "truth" / name).stat().st_size > 0, name
    assert "judged on the ground truth" in (tmp_path / "truth" / "report.md").read_text()
    series = series_from_ulog(ULOG_DIR / MPPI, state="estimate")
    from harness.scenario_io import load_scenario

    log = judge_series(series, JudgeOptions(scenario=load_scenario(ROOT / "scenarios" / "circle_nominal.yaml"),
                                            ref_offset_s=4.83, ref_speed=0.55)).log  # fmt: skip
    assert not log.exit_status.crashed


@needs_logs
def test_a_truncated_or_corrupt_log_is_one_line_and_exit_2(tmp_path: Path) -> None:
    raw = lzma.decompress((ULOG_DIR / PID).read_bytes())
    (tmp_path / "cut.ulg").write_bytes(raw[: len(raw) // 3])
    (tmp_path / "cut.ulg.xz").write_bytes((ULOG_DIR / PID).read_bytes()[:100000])
    for name, why in (("cut.ulg", "truncated"), ("cut.ulg.xz", "corrupt or truncated xz")):
        out = tmp_path / f"out-{name}"
        code, text = _run("log", str(tmp_path / name), "--out", str(out))
        assert code == 2 and why in text and len(text.strip().splitlines()) == 1 and not out.exists(), text


@pytest.fixture(scope="module")
def heavy_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s flight of a plant 10 % heavier, 20 % more drag and 1.5x slower motors than table1."""
    out = tmp_path_factory.mktemp("heavy") / "run"
    code, text = _run("run", str(ROOT / "fixtures" / "scenarios" / "star_heavy_mismatch.yaml"), "--out", str(out),
                      "-q")  # fmt: skip
    assert code == 0, text
    return out


def test_a_vehicle_fitted_from_a_run_folder(heavy_run: Path, tmp_path: Path) -> None:
    """fit-vehicle on the run folder: the plant's mass, drag and motor time constant within 10 %,
    written into a vehicle file that loads, with the held-out replay better than table1's."""
    from harness.core import parse_vehicle_file

    out = tmp_path / "heavy.yaml"
    code, text = _run("fit-vehicle", str(heavy_run), "--out", str(out))
    assert code == 0, text
    v = parse_vehicle_file(out)
    t1 = load_vehicle("table1")
    assert abs(v.mass_kg / (1.1 * t1.mass_kg) - 1) < 0.1
    assert all(abs(d / (1.2 * d1) - 1) < 0.1 for d, d1 in zip(v.drag_n_per_mps, t1.drag_n_per_mps, strict=True))
    assert abs(v.motor_tau_s / (1.5 * t1.motor_tau_s) - 1) < 0.1
    body = out.read_text()
    assert "+-" in body and "residual rms" in body and "held-out check" in body and "NOT better" not in body
    assert "rate loop roll" in body and "not identifiable" in body  # trajectory.csv has no commanded rates (yet)


def test_an_export_opens_in_pyulog_and_reads_back_with_the_runs_metrics(heavy_run: Path, tmp_path: Path) -> None:
    """sampi export -> pyulog's ulog_info (PX4's topic names) -> sampi log: the run's MAE; sampi
    compare RUN LOG.ulg: the same numbers side by side."""
    ulg = tmp_path / "heavy.ulg"
    code, text = _run("export", str(heavy_run), "--out", str(ulg))
    assert code == 0, text
    u = pyulog.ULog(str(ulg))
    names = {d.name for d in u.data_list}
    assert {"vehicle_local_position", "vehicle_attitude", "vehicle_thrust_setpoint", "actuator_motors",
            "trajectory_setpoint", "vehicle_status"} <= names  # fmt: skip
    from pyulog.info import show_info

    show_info(u, False)
    run = json.loads((heavy_run / "summary.json").read_text())
    code, text = _run("log", str(ulg), "--vehicle", "table1", "--out", str(tmp_path / "back"))
    assert code == 0, text
    back = json.loads((tmp_path / "back" / "summary.json").read_text())
    assert abs(back["mae_m"] - run["mae_m"]) < 1e-5 and abs(back["max_error_m"] - run["max_error_m"]) < 1e-5
    code, text = _run("compare", str(heavy_run), str(ulg), "--out", str(tmp_path / "cmp"))
    assert code == 0 and "not worse" in text, text
    rows = json.loads((tmp_path / "cmp" / "compare.json").read_text())["rows"]
    mae = next(r for r in rows if r["metric"] == "mae_m")
    assert abs(mae["a"] - mae["b"]) < 1e-5 and (tmp_path / "cmp" / "overlay_00.png").is_file()
