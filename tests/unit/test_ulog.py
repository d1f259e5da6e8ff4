"""harness.logs on small synthetic ULogs written with our own writer: what pyulog reads back, the
frames of what the reader returns, the grid, the segments, the references, the crash bounds, bad
files, the export, and the fit's least squares on signals whose answers are known."""

from __future__ import annotations

import io
import lzma
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.core import CTBR, Effect, VehicleParams, quat_from_yaw, quat_to_rot
from harness.logs import LogError
from harness.logs.ulog_writer import ULogWriter
from harness.mavlink import frames

pyulog = pytest.importorskip("pyulog", reason="the logs extra (pyulog) is not installed")

from harness.logs.judge import JudgeOptions, judge_series  # noqa: E402
from harness.logs.series import series_from_ulog  # noqa: E402
from harness.scenario_io import load_scenario, load_vehicle  # noqa: E402

T0 = 1.0  # log time of the first state sample


def circle_enu(t: np.ndarray, radius: float = 1.0, period: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    w = 2 * math.pi / period
    p = np.column_stack([radius * np.cos(w * t), radius * np.sin(w * t), 1.0 + 0.1 * t])
    v = np.column_stack([-radius * w * np.sin(w * t), radius * w * np.cos(w * t), np.full_like(t, 0.1)])
    return p, v


def write_log(path: Path, *, t_end: float = 6.0, state_hz: float = 125.0, cmd_hz: float = 50.0,
              offboard: tuple[float, float] = (1.5, 5.5), pos_fn=None, setpoint_offset_enu=(0.0, 0.0, 0.1),
              lacks: tuple[str, ...] = (), truth: bool = False, nav_after: int = 4, setpoints_until: float = math.inf,
              attitude_until: float = math.inf) -> dict[str, np.ndarray]:  # fmt: skip
    """A flight: states at state_hz (NED/FRD, as PX4 logs them), setpoints at cmd_hz, OFFBOARD over
    `offboard`. Returns the ENU/FLU truth it was made from."""
    pos_fn = pos_fn or circle_enu
    w = ULogWriter()
    w.info("sys_name", "PX4")
    w.info("ver_hw", "TEST")
    w.param("MPC_THR_HOVER", 0.5)
    t = np.arange(T0, t_end, 1.0 / state_hz)
    p, v = pos_fn(t - T0)
    yaw = 0.3 * (t - T0)
    q = np.array([quat_from_yaw(y) for y in yaw])
    rates = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, 0.3)])
    us = np.round(t * 1e6).astype(np.int64)
    topics = ("vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth") if truth else (
        "vehicle_local_position", "vehicle_attitude")  # fmt: skip
    if "position" not in lacks:
        lp = w.topic(topics[0], [("uint64_t", "timestamp_sample"), ("float", "x"), ("float", "y"), ("float", "z"),
                                 ("float", "vx"), ("float", "vy"), ("float", "vz")])  # fmt: skip
        pn, vn = frames.enu_to_ned(p), frames.enu_to_ned(v)
        w.add_rows(lp, us, {"timestamp_sample": us, "x": pn[:, 0], "y": pn[:, 1], "z": pn[:, 2], "vx": vn[:, 0],
                            "vy": vn[:, 1], "vz": vn[:, 2]})  # fmt: skip
    if "attitude" not in lacks:
        att = w.topic(topics[1], [("uint64_t", "timestamp_sample"), ("float[4]", "q")])
        m = t < attitude_until
        w.add_rows(att, us[m], {"timestamp_sample": us[m], "q": frames.quats_enu_flu_to_ned_frd(q[m])})
    av = w.topic("vehicle_angular_velocity", [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")])
    w.add_rows(av, us, {"timestamp_sample": us, "xyz": frames.flu_to_frd(rates)})
    tc = np.arange(T0, t_end, 1.0 / cmd_hz)
    uc = np.round(tc * 1e6).astype(np.int64)
    rs = w.topic("vehicle_rates_setpoint", [("float", "roll"), ("float", "pitch"), ("float", "yaw"),
                                            ("float[3]", "thrust_body")])  # fmt: skip
    thrust_body = np.zeros((len(tc), 3))
    thrust_body[:, 2] = -0.45
    w.add_rows(rs, uc, {"roll": 0.1, "pitch": -0.2, "yaw": 0.3, "thrust_body": thrust_body})
    if "setpoint" not in lacks:
        ps, _ = pos_fn(tc - T0)
        ps = ps + np.asarray(setpoint_offset_enu)
        tsp = w.topic("trajectory_setpoint", [("float[3]", "position"), ("float[3]", "velocity")])
        m = tc < setpoints_until
        w.add_rows(tsp, uc[m], {"position": frames.enu_to_ned(ps[m]), "velocity": 0.0})
    vs = w.topic("vehicle_status", [("uint8_t", "nav_state"), ("uint8_t", "arming_state")])
    a, b = offboard
    w.add_rows(vs, np.round(np.array([0.5, a, b]) * 1e6), {"nav_state": [4, 14, nav_after], "arming_state": 2})
    path.write_bytes(w.to_bytes())
    return {"t": t, "p": p, "v": v, "q": q, "rates": rates}


def test_the_writer_writes_what_pyulog_reads(tmp_path: Path) -> None:
    w = ULogWriter(start_us=123)
    w.info("sys_name", "sampi")
    w.param("MPC_THR_HOVER", 0.49)
    w.param("SYS_AUTOSTART", 10040)
    top = w.topic("vehicle_local_position", [("float", "x"), ("double", "t"), ("float[3]", "v"), ("uint8_t", "n")])
    w.add_rows(top, [1000, 2000, 3000], {"x": [1, 2, 3], "t": [0.5, 0.25, 0.125], "v": np.arange(9).reshape(3, 3),
                                          "n": [14, 14, 4]})  # fmt: skip
    w.log(1500, "hello")
    u = pyulog.ULog(io.BytesIO(w.to_bytes()))
    d = u.get_dataset("vehicle_local_position").data
    assert u.start_timestamp == 123
    assert d["timestamp"].tolist() == [1000, 2000, 3000]
    assert d["x"].tolist() == [1, 2, 3] and d["t"].tolist() == [0.5, 0.25, 0.125]
    assert d["v[1]"].tolist() == [1, 4, 7] and d["n"].tolist() == [14, 14, 4]
    assert u.initial_parameters["SYS_AUTOSTART"] == 10040 and abs(u.initial_parameters["MPC_THR_HOVER"] - 0.49) < 1e-7
    assert u.msg_info_dict["sys_name"] == "sampi"
    assert [m.message for m in u.logged_messages] == ["hello"]


def test_the_reader_returns_enu_flu(tmp_path: Path) -> None:
    truth = write_log(tmp_path / "a.ulg")
    s = series_from_ulog(tmp_path / "a.ulg")
    assert np.allclose(s.pos_w_m.t_s, truth["t"])
    assert np.allclose(s.pos_w_m.v, truth["p"], atol=1e-5) and np.allclose(s.vel_w_mps.v, truth["v"], atol=1e-5)
    assert all(abs(abs(np.dot(a, b)) - 1) < 1e-6 for a, b in zip(s.q_wb.v, truth["q"], strict=True))
    assert np.allclose(s.rate_b_radps.v, truth["rates"], atol=1e-6)
    assert np.allclose(s.rate_sp_b_radps.v[0], [0.1, 0.2, -0.3], atol=1e-6)  # FRD (0.1, -0.2, 0.3) in the log
    assert np.allclose(s.thrust_sp_norm.v[:, 0], 0.45, atol=1e-6)
    assert s.state_source.startswith("estimate")


def test_an_xz_log_reads_as_the_plain_one(tmp_path: Path) -> None:
    write_log(tmp_path / "a.ulg")
    (tmp_path / "a.ulg.xz").write_bytes(lzma.compress((tmp_path / "a.ulg").read_bytes()))
    a, b = series_from_ulog(tmp_path / "a.ulg"), series_from_ulog(tmp_path / "a.ulg.xz")
    assert np.array_equal(a.pos_w_m.v, b.pos_w_m.v)


def test_the_ground_truth_is_preferred_and_named(tmp_path: Path) -> None:
    write_log(tmp_path / "a.ulg", truth=True)
    s = series_from_ulog(tmp_path / "a.ulg")
    assert s.state_source.startswith("ground truth (vehicle_local_position_groundtruth")
    with pytest.raises(LogError, match="vehicle_local_position"):
        series_from_ulog(tmp_path / "a.ulg", state="estimate")


@pytest.mark.parametrize(("lacks", "named"), [("position", "vehicle_local_position"), ("attitude", "vehicle_attitude")])
def test_a_missing_message_is_named(tmp_path: Path, lacks: str, named: str) -> None:
    write_log(tmp_path / "a.ulg", lacks=(lacks,))
    with pytest.raises(LogError, match=named):
        series_from_ulog(tmp_path / "a.ulg")


def test_bad_files_are_one_line(tmp_path: Path) -> None:
    write_log(tmp_path / "a.ulg")
    raw = (tmp_path / "a.ulg").read_bytes()
    cases = {
        "truncated.ulg": (raw[: len(raw) // 2 + 1], "truncated"),
        "text.ulg": (b"not a log at all" * 10, "not a ULog"),
        "short.ulg.xz": (lzma.compress(raw)[:200], "corrupt or truncated xz"),
    }
    for name, (data, why) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(LogError, match=why) as e:
            series_from_ulog(tmp_path / name)
        assert "\n" not in str(e.value)
    with pytest.raises(LogError, match="no such file"):
        series_from_ulog(tmp_path / "absent.ulg")


def test_without_pyulog_the_error_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write_log(tmp_path / "a.ulg")
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(LogError, match=r"install the logs extra"):
        series_from_ulog(tmp_path / "a.ulg")


def test_judged_on_the_logs_setpoints_over_the_offboard_segment(tmp_path: Path) -> None:
    """Setpoints 0.1 m above the flown path: MAE 0.1 m; the grid is the command rate, t = 0 at the
    OFFBOARD start, and the rows are the segment's."""
    write_log(tmp_path / "a.ulg", offboard=(1.5, 5.5))
    j = judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions())
    log = j.log
    assert j.extra["log"]["grid_hz"] == 50.0 and log.control_dt_s == 0.02
    assert j.segment is not None and (j.segment.kind, j.segment.t0_s, j.segment.t1_s) == ("offboard", 1.5, 5.5)
    assert abs(log.t_s[0]) < 1e-9 and len(log.t_s) == 200
    err = np.linalg.norm(log.pos_w_m - log.ref_pos_w_m, axis=1)
    assert np.allclose(err, 0.1, atol=2e-3)  # the setpoint is held up to 20 ms behind the path
    assert log.exit_status.completed


def test_a_state_topic_is_interpolated_onto_the_grid(tmp_path: Path) -> None:
    """States at 125 Hz, the grid at 50 Hz: a position linear in time is exact between samples."""
    def line(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.column_stack([0.3 * t, -0.2 * t, 1 + 0.1 * t]), np.tile([0.3, -0.2, 0.1], (len(t), 1))

    write_log(tmp_path / "a.ulg", pos_fn=line, state_hz=125.0, cmd_hz=50.0)
    j = judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions())
    t_log = j.grid_t_s - T0
    assert np.allclose(j.log.pos_w_m, line(t_log)[0], atol=1e-5)


def test_without_a_fresh_setpoint_there_is_nothing_to_judge(tmp_path: Path) -> None:
    write_log(tmp_path / "a.ulg", lacks=("setpoint",))
    with pytest.raises(LogError, match="no position setpoint"):
        judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions())


def test_a_setpoint_from_before_the_segment_is_no_reference(tmp_path: Path) -> None:
    """Setpoints stop 10 ms before OFFBOARD (a hold setpoint, then a body-rate stream): nothing in
    the OFFBOARD segment is judged against them, though the last is fresher than STALE_SETPOINT_S."""
    write_log(tmp_path / "a.ulg", offboard=(1.5, 5.5), setpoints_until=1.49)
    with pytest.raises(LogError, match="nothing to judge in OFFBOARD segment 1"):
        judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions())


def test_a_scenario_aligned_at_offboard_with_offset_and_speed(tmp_path: Path, root: Path) -> None:
    """A vehicle flying circle_nominal's reference at half speed, 1 s after OFFBOARD: the matching
    alignment judges it near zero error, the plain one does not."""
    loaded = load_scenario(root / "scenarios" / "circle_nominal.yaml")
    from harness.trajectories import make_trajectory

    traj = make_trajectory(loaded.scenario.trajectory)
    a0 = 1.5  # OFFBOARD starts; the reference starts 1 s later at 0.5x

    def flown(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = np.clip((t + T0 - a0 - 1.0) * 0.5, 0.0, None)
        pv = [traj.pos_vel_acc(float(x)) for x in tau]
        return np.array([p for p, _, _ in pv]), np.array([0.5 * v for _, v, _ in pv])

    write_log(tmp_path / "a.ulg", pos_fn=flown, t_end=30.0, offboard=(a0, 29.0))
    s = series_from_ulog(tmp_path / "a.ulg")
    good = judge_series(s, JudgeOptions(scenario=loaded, ref_offset_s=1.0, ref_speed=0.5)).log
    plain = judge_series(s, JudgeOptions(scenario=loaded)).log
    assert np.max(np.linalg.norm(good.pos_w_m - good.ref_pos_w_m, axis=1)) < 0.01
    assert abs(good.t_s[0]) < 1e-9 and abs(good.planned_s - 24.0) < 1e-9 and good.exit_status.completed
    assert np.mean(np.linalg.norm(plain.pos_w_m - plain.ref_pos_w_m, axis=1)) > 0.5


def test_an_offboard_segment_shorter_than_the_scenario_is_aborted(tmp_path: Path, root: Path) -> None:
    loaded = load_scenario(root / "scenarios" / "circle_nominal.yaml")  # 12 s
    write_log(tmp_path / "a.ulg", offboard=(1.5, 5.5))
    log = judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions(scenario=loaded)).log
    assert log.exit_status.name == "ABORTED" and log.exit_status.stopped


def test_the_floor_on_a_ground_truth_once_airborne(tmp_path: Path) -> None:
    """Judged on a truth that comes down through z = 0 after flying: GROUND; the same descent in a
    landing mode after OFFBOARD is no crash."""
    def down(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.column_stack([0 * t, 0 * t, 1.0 - 0.3 * t]), np.tile([0.0, 0.0, -0.3], (len(t), 1))

    write_log(tmp_path / "a.ulg", pos_fn=down, truth=True, offboard=(1.5, 5.9), setpoint_offset_enu=(0, 0, 0))
    log = judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions()).log
    assert log.exit_status.name == "GROUND"
    assert abs(log.exit_t_s - (1 / 0.3 + T0 - 1.5)) < 0.03  # z = 0 at 3.33 s of flight
    write_log(tmp_path / "b.ulg", pos_fn=down, truth=True, offboard=(1.5, 3.0), setpoint_offset_enu=(0, 0, 0),
              nav_after=18)  # fmt: skip
    log = judge_series(series_from_ulog(tmp_path / "b.ulg"), JudgeOptions(segment="armed")).log
    assert log.exit_status.completed


def test_rows_without_a_state_sample_are_left_out_not_diverged(tmp_path: Path) -> None:
    """The attitude topic stops at 4 s (a dropout, a cut topic): the rows after it are missing data,
    not a non-finite state."""
    write_log(tmp_path / "a.ulg", offboard=(1.5, 5.5), attitude_until=4.0)
    j = judge_series(series_from_ulog(tmp_path / "a.ulg"), JudgeOptions())
    assert j.log.exit_status.completed and np.isfinite(j.log.state).all()
    assert j.grid_t_s is not None and j.grid_t_s[-1] < 4.0 and any("rows left out" in n for n in j.extra["notes"])


def test_segments_by_name(tmp_path: Path) -> None:
    write_log(tmp_path / "a.ulg", offboard=(1.5, 3.0))
    s = series_from_ulog(tmp_path / "a.ulg")
    for spec, kind in (("armed", "armed"), ("all", "all"), ("2:3", "window"), ("offboard:1", "offboard")):
        assert judge_series(s, JudgeOptions(segment=spec)).segment.kind == kind  # type: ignore[union-attr]
    for bad in ("offboard:2", "3:2", "nonsense"):
        with pytest.raises(LogError, match="--segment"):
            judge_series(s, JudgeOptions(segment=bad))


def test_an_export_reads_back_with_the_same_metrics(tmp_path: Path) -> None:
    """A run folder (written by harness.record from a FlightLog) -> export -> sampi log: the same
    MAE; pyulog reads PX4's topic names in NED."""
    from harness.core import ExitStatus
    from harness.flightlog import FlightLog
    from harness.logs.export import export_series
    from harness.logs.series import series_from_run
    from harness.metrics import mae_m
    from harness.record import write_csv

    n = 300
    t = np.arange(n) * 0.01
    p, v = circle_enu(t)
    x = np.zeros((n, 13))
    x[:, 0:3], x[:, 3:6] = p, v
    x[:, 6:10] = [quat_from_yaw(0.2 * ti) for ti in t]
    ref = p + np.array([0.05, -0.02, 0.03])
    params = load_vehicle("table1")
    flight = FlightLog("synthetic", "px4_pid", "px4_like", 0, 0.01, t, x, ref, v, np.full(n, 8.0), np.zeros((n, 3)),
                       "ctbr", np.full((n, 4), 2.0), np.zeros(n), exit_status=ExitStatus.COMPLETED,
                       exit_t_s=n * 0.01, planned_s=n * 0.01)  # fmt: skip
    run = tmp_path / "run"
    run.mkdir()
    write_csv(run / "trajectory.csv", flight)
    e = export_series(series_from_run(run), params, tmp_path / "run.ulg", "synthetic")
    assert e.rows == n and "vehicle_rates_setpoint" in e.topics and not e.left_out  # the csv has commanded rates
    u = pyulog.ULog(str(tmp_path / "run.ulg"))
    lp = u.get_dataset("vehicle_local_position").data
    assert np.allclose(lp["x"], p[:, 1], atol=1e-5) and np.allclose(lp["z"], -p[:, 2], atol=1e-5)  # north, down
    back = judge_series(series_from_ulog(tmp_path / "run.ulg"), JudgeOptions(vehicle=params)).log
    assert len(back.t_s) == n and np.allclose(back.t_s, t)
    assert abs(mae_m(back) - mae_m(flight)) < 1e-5
    assert np.allclose(back.thrust_cmd_n, 8.0, atol=1e-4)  # through the thrust map and back


def test_the_least_squares_lag_and_its_profile_find_a_known_time_constant() -> None:
    """A first-order lag of a random held input, tau 0.047 s (between two grid points, 0.0447 and
    0.0501), with noise: the refined minimum is within 1 ms of it and within its stated uncertainty
    (3 sigma)."""
    from harness.logs.fit import TAU_GRID_S, _curvature_sigma, _profile_min, lag

    rng = np.random.default_rng(1)
    t = np.arange(0, 10, 1 / 500)
    u = np.repeat(rng.uniform(0, 1, len(t) // 25), 25)
    y = lag(t, u, 0.047, 0.0) + rng.normal(0, 0.01, len(t))
    rss = np.array([np.sum((lag(t, u, tau, 0.0) - y) ** 2) for tau in TAU_GRID_S])
    tau, curv, interior = _profile_min(TAU_GRID_S, rss)
    sigma = _curvature_sigma(lag(t, u, tau, 0.0) - y, curv, 1)
    assert interior and sigma is not None and abs(tau - 0.047) < min(3 * sigma, 1e-3)


def test_a_flat_profile_is_not_identifiable() -> None:
    from harness.logs.fit import _profile_min

    grid = np.geomspace(0.01, 1, 10)
    assert _profile_min(grid, np.linspace(2.0, 1.0, 10))[2] is False  # the minimum at the edge


def test_replay_beats_constant_velocity_on_the_plant_it_was_made_with(tmp_path: Path) -> None:
    """A log flown by px4_like itself (open loop, its own state and setpoints): replayed through
    px4_like with the same vehicle the prediction error is tiny, below constant velocity's."""
    from harness.logs.judge import choose_segment
    from harness.logs.replay import replay
    from harness.plants import PX4LikePlant

    params = load_vehicle("table1")
    plant = PX4LikePlant(params)
    x0 = np.zeros(13)
    x0[2], x0[6] = 1.0, 1.0
    plant.reset(x0)
    dt = 1e-3
    ts, xs, cmds = [], [], []
    hover = params.hover_thrust_n
    for k in range(3000):
        tk = k * dt
        if k % 20 == 0:  # 50 Hz setpoints
            cmd = CTBR(hover * (1.0 + 0.1 * math.sin(2 * tk)), np.array([0.5 * math.sin(3 * tk), 0.3, 0.0]))
            cmds.append((tk, cmd))
        if k % 8 == 0:  # 125 Hz states
            ts.append(tk)
            xs.append(plant.state)
        plant.step(dt, cmd, Effect())
    w = ULogWriter()
    xs_a = np.array(xs)
    us = np.round((np.array(ts) + T0) * 1e6)
    lp = w.topic("vehicle_local_position", [("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"),
                                            ("float", "vy"), ("float", "vz")])  # fmt: skip
    pn, vn = frames.enu_to_ned(xs_a[:, 0:3]), frames.enu_to_ned(xs_a[:, 3:6])
    w.add_rows(lp, us, {"x": pn[:, 0], "y": pn[:, 1], "z": pn[:, 2], "vx": vn[:, 0], "vy": vn[:, 1], "vz": vn[:, 2]})
    att = w.topic("vehicle_attitude", [("float[4]", "q")])
    w.add_rows(att, us, {"q": frames.quats_enu_flu_to_ned_frd(xs_a[:, 6:10])})
    av = w.topic("vehicle_angular_velocity", [("float[3]", "xyz")])
    w.add_rows(av, us, {"xyz": frames.flu_to_frd(xs_a[:, 10:13])})
    rs = w.topic("vehicle_rates_setpoint", [("float", "roll"), ("float", "pitch"), ("float", "yaw"),
                                            ("float[3]", "thrust_body")])  # fmt: skip
    uc = np.round((np.array([c[0] for c in cmds]) + T0) * 1e6)
    r = frames.flu_to_frd(np.array([c[1].rate_b_radps for c in cmds]))
    tb = np.zeros((len(cmds), 3))
    tb[:, 2] = frames.thrust_body_frd_from_collective(
        np.array([frames.thrust_to_normalized(c[1].thrust_n, params) for c in cmds]))
    w.add_rows(rs, uc, {"roll": r[:, 0], "pitch": r[:, 1], "yaw": r[:, 2], "thrust_body": tb})
    (tmp_path / "p.ulg").write_bytes(w.to_bytes())
    s = series_from_ulog(tmp_path / "p.ulg")
    seg = choose_segment(s, "all")
    res = replay(s, "px4_like", params, seg, lengths_s=(0.5,), step_s=0.5)
    st = res.stats(0.5)
    assert st["windows"] >= 3 and st["beats_constant_velocity"]
    assert st["pos_err_m_median"] < 0.02  # states only at 125 Hz, float32, motors reset to hover
    other = replay(s, "px4_like", params.model_copy(update={"mass_kg": 1.5 * params.mass_kg}), seg, lengths_s=(0.5,),
                   step_s=0.5)  # fmt: skip
    assert other.stats(0.5)["pos_err_m_median"] > 3 * st["pos_err_m_median"]


def test_body_rates_derived_from_attitudes() -> None:
    from harness.logs.series import rates_from_quats

    t = np.arange(0, 1, 0.01)
    w = np.array([0.2, -0.4, 0.7])
    q = [np.array([1.0, 0.0, 0.0, 0.0])]
    for _ in t[1:]:  # constant body rate
        a = np.linalg.norm(w) * 0.01
        dq = np.concatenate([[math.cos(a / 2)], math.sin(a / 2) * w / np.linalg.norm(w)])
        from harness.core import quat_mul

        q.append(quat_mul(q[-1], dq))
    assert np.allclose(rates_from_quats(t, np.array(q)), w, atol=1e-4)
    assert quat_to_rot(q[0]).shape == (3, 3)


def test_vehicle_params_of_a_fit_validate(tmp_path: Path) -> None:
    """The fitted vehicle is a valid VehicleParams: _fitted_vehicle clips a negative drag to 0 and
    says so."""
    from harness.logs.fit import Estimate, _fitted_vehicle

    notes: list[str] = []
    est = {"mass_kg": Estimate("mass_kg", 1.2, 0.01, "kg"), "drag_x": Estimate("drag_x", -0.01, 0.02, "N/(m/s)"),
           "motor_tau_s": Estimate("motor_tau_s", 0.04, 0.001, "s")}  # fmt: skip
    v = _fitted_vehicle(VehicleParams(), est, 1.0, None, "x", notes)
    assert v.mass_kg == 1.2 and v.drag_n_per_mps[0] == 0.0 and v.motor_tau_s == 0.04 and v.name == "x"
    assert any("negative" in n for n in notes)


def test_attitudes_interpolate_across_a_sign_flip() -> None:
    """q and -q are one attitude (the frames module returns w >= 0, so a heading through 180 deg
    flips the sign): halfway between two samples 10 deg apart is 5 deg from each, not a blend
    through the origin."""
    from harness.logs.series import Signal

    q1 = quat_from_yaw(math.radians(175.0))
    q2 = -quat_from_yaw(math.radians(185.0))  # w >= 0: the sign PX4's conversion gives
    sig = Signal(np.array([0.0, 1.0]), np.array([q1, q2]), "test")
    mid = sig.quat_interp(np.array([0.5]))[0]
    yaw = math.degrees(math.atan2(quat_to_rot(mid)[1, 0], quat_to_rot(mid)[0, 0])) % 360
    assert abs(yaw - 180.0) < 1e-6
