"""The CasADi NMPC, the guidance modes, the shared-memory exchange and its faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("casadi")

import contextlib
import itertools

from controller import guidance
from controller.guidance import GuidanceConfig, Plan, SimtimeGuidance, shift_plan
from controller.nmpc import GaussNewtonNMPC, NMPCConfig, NMPCSpec, discrete_model, make_nmpc, reference_states
from controller.shm import SharedSlot
from harness import BLAS_THREAD_VARS
from harness.core import POS, RATE, RefWindow, VehicleParams, hover_state, rk4_step
from harness.flightlog import FlightLog
from harness.trajectories import CircleConfig, HoverConfig, make_trajectory, ref_window


def _window(traj_cfg: object, t: float, cfg: NMPCConfig) -> RefWindow:
    """The reference at t on the NMPC's own grid (what a guidance post takes)."""
    traj = make_trajectory(traj_cfg)  # type: ignore[arg-type]
    return ref_window(traj, t, cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps)


def _ref(traj_cfg: object, t: float, cfg: NMPCConfig, params: VehicleParams) -> np.ndarray:
    """The NMPC's reference states at t (what its solve takes)."""
    return reference_states(_window(traj_cfg, t, cfg), params.gravity_mps2)


def test_nmpc_model_agrees_with_the_reference_model(params: VehicleParams) -> None:
    cfg = NMPCSpec()
    f = discrete_model(params, cfg)
    x = hover_state(np.array([0.1, 0.2, 1.0]), yaw_rad=0.4)
    x[3:6] = [0.4, -0.3, 0.1]
    u = np.array([8.2, 0.5, -0.3, 0.2])
    sigma = np.array([0.1, -0.05, -0.3, 1e-4, -1e-4, 0.0])
    xn = np.asarray(f(x, u, sigma)).ravel()
    ref = x.copy()
    gain = np.asarray(cfg.rate_gain)
    for _ in range(100):
        tau = params.inertia * gain * (u[1:] - ref[RATE])
        ref = rk4_step(ref, 0.001, u[0], tau, params, sigma[:3], sigma[3:])
    assert np.abs(xn[POS] - ref[POS]).max() < 1e-3
    assert np.abs(xn - ref).max() < 5e-3


@pytest.mark.parametrize("solver", ["gn", "ipopt"])
def test_nmpc_brings_an_offset_hover_back_and_its_cost_decreases(params: VehicleParams, solver: str) -> None:
    cfg = NMPCSpec(solver=solver)  # type: ignore[arg-type]
    nmpc = make_nmpc(cfg, params)
    ref = _ref(HoverConfig(type="hover", altitude_m=1.0), 0.0, cfg, params)
    x = hover_state(np.array([0.5, -0.4, 0.7]))
    f = discrete_model(params, cfg)
    errors = []
    for _ in range(15):  # closed loop on the model, one 0.1 s step per solve
        sol = nmpc.solve(x, ref, np.zeros(6))
        assert sol.ok and sol.u.shape == (20, 4) and sol.x.shape == (21, 13)
        assert np.all(sol.u[:, 0] >= 0) and np.all(sol.u[:, 0] <= params.collective_max_n + 1e-6)
        x = np.asarray(f(x, sol.u[0], np.zeros(6))).ravel()
        errors.append(np.linalg.norm(x[POS] - ref[0, POS]))
    assert errors[-1] < 0.05 < errors[0]


def test_gauss_newton_iterations_decrease_the_cost(params: VehicleParams) -> None:
    ref = _ref(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0), 0.0, NMPCSpec(), params)
    x = hover_state(ref[0, POS] + np.array([0.2, -0.1, 0.1]))
    costs = []
    for iters in (1, 2, 4, 8):
        nmpc = GaussNewtonNMPC(NMPCSpec(gn_iterations=iters), params)
        sol = nmpc.solve(x, ref, np.zeros(6), warm=False)
        costs.append(float(sol.status.split()[-1]))
    hover_cost = GaussNewtonNMPC(NMPCSpec(), params)._cost(
        np.vstack([x, np.tile(x, (20, 1))]), np.tile([params.hover_thrust_n, 0, 0, 0], (20, 1)), ref
    )
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(costs))
    assert costs[0] < hover_cost


def test_nmpc_tracks_a_circle_in_closed_loop_on_the_model(params: VehicleParams) -> None:
    cfg = NMPCSpec()
    nmpc = make_nmpc(cfg, params)
    circle = CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=1.0)
    x = hover_state(np.array([1.0, 0.0, 1.0]))
    f = discrete_model(params, cfg)
    errs = []
    for k in range(40):
        ref = _ref(circle, 0.1 * k, cfg, params)
        errs.append(np.linalg.norm(x[POS] - ref[0, POS]))
        x = np.asarray(f(x, nmpc.solve(x, ref, np.zeros(6)).u[0], np.zeros(6))).ravel()
    assert max(errs) < 0.1


def test_shift_plan_by_age() -> None:
    u = np.column_stack([np.arange(20.0), np.zeros(20), np.zeros(20), np.zeros(20)])
    plan = Plan(t_s=1.0, u=u, dt_s=0.1)
    shifted = shift_plan(plan, 1.25, 10, 0.1)
    assert np.allclose(shifted[:, 0], 2.5 + np.arange(10))
    assert np.allclose(shift_plan(plan, 3.5, 3, 0.1)[:, 0], 19.0)  # held past its end


@pytest.mark.parametrize("worker", [True, False])
def test_simtime_guidance_rate_latency_and_staleness(params: VehicleParams, worker: bool) -> None:
    cfg = GuidanceConfig(rate_hz=20.0, latency_s=0.02, max_age_s=0.3, worker=worker)
    g = SimtimeGuidance(cfg, NMPCSpec(), params)
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    got = []
    for k in range(30):  # 0.3 s at 100 Hz
        t = 0.01 * k
        g.post(t, x, _window(HoverConfig(type="hover"), t, cfg.nmpc), np.zeros(6))
        got.append(g.latest(t, 10, 0.1) is not None)
    assert g.stats.solves == 6  # at 0.00, 0.05, ..., 0.25
    assert got[:2] == [False, False] and all(got[2:])  # available 20 ms after the first solve
    assert g.latest(1.0, 10, 0.1) is None  # older than max_age_s: ignored
    assert g.stats.stale == 1
    g.close()


@pytest.mark.parametrize("worker", [True, False])
def test_a_failed_solve_is_counted_and_ignored(params: VehicleParams, worker: bool) -> None:
    g = SimtimeGuidance(GuidanceConfig(worker=worker), NMPCSpec(), params)
    ref = _window(HoverConfig(type="hover"), 0.0, g.cfg.nmpc)
    bad = hover_state(np.array([0.0, 0.0, 1.0]))
    bad[3] = np.nan
    g.post(0.0, bad, ref, np.zeros(6))
    assert g.latest(0.05, 10, 0.1) is None and g.stats.failures == 1
    assert g.stats.events[0]["event"] == "failed_solve"
    good = hover_state(np.array([0.0, 0.0, 1.0]))
    g.post(0.06, good, _window(HoverConfig(type="hover"), 0.06, g.cfg.nmpc), np.zeros(6))
    assert g.latest(0.07, 10, 0.1) is not None and g.summary()["solves"] == 2
    g.close()


def test_a_lost_simtime_worker_is_replaced_in_the_flights_process(params: VehicleParams) -> None:
    g = SimtimeGuidance(GuidanceConfig(), NMPCSpec(), params)
    x = hover_state(np.array([0.1, 0.0, 1.0]))
    plans = []
    for k in range(12):  # 0.24 s at 50 Hz; the worker is killed after its third plan
        t = 0.02 * k
        if k == 3:
            assert g._worker is not None and g.summary()["functions"].startswith("in the worker: ")
            g._worker.process.kill()
            g._worker.process.wait()
        g.post(t, x, _window(HoverConfig(type="hover"), t, g.cfg.nmpc), np.zeros(6))
        plans.append(g.latest(t + 0.01, 10, 0.1))
    assert all(p is not None for p in plans)
    summary = g.summary()
    assert summary["solves"] == 12 and summary["failures"] == 0
    lost = [e for e in summary["events"] if e["event"] == "worker_lost"]
    assert (
        len(lost) == 1
        and lost[0]["t_s"] == pytest.approx(0.06)
        and "solving in the flight's process" in lost[0]["detail"]
    )
    assert not summary["functions"].startswith("in the worker")  # in-process from then on
    g.close()


class _Terminated(BaseException):
    pass


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_just_after_an_answer_loses_neither_the_answer_nor_the_worker(
    params: VehicleParams, monkeypatch: pytest.MonkeyPatch, signum: int
) -> None:
    """Ctrl-C (or SIGTERM, which the runner raises as an exception while flying) lands anywhere
    in a flight: once (in CI) just after the worker's answer was read and before it was counted,
    and the summary then waited for that answer again and dropped the worker. The signal is held
    until the answer is counted, then given to its handler."""

    def terminated(signum: int, frame: object) -> None:
        raise _Terminated

    if signum == signal.SIGTERM:
        old = signal.signal(signal.SIGTERM, terminated)  # restored below
    g = SimtimeGuidance(GuidanceConfig(), NMPCSpec(), params)
    g.ready()
    assert g._worker is not None
    read = g._worker._read

    def read_then_signal(seq: int, timeout_s: float) -> tuple[float, float, np.ndarray, str]:
        answer = read(seq, timeout_s)
        if seq == 3:
            signal.raise_signal(signum)
        return answer

    monkeypatch.setattr(g._worker, "_read", read_then_signal)
    monkeypatch.setattr(guidance, "LOCKSTEP_TIMEOUT_S", 3.0)
    try:
        with pytest.raises(KeyboardInterrupt if signum == signal.SIGINT else _Terminated):
            _fly_guidance(g, params, 0.2, 0.01)
        s = g.summary()
    finally:
        g.close()
        if signum == signal.SIGTERM:
            signal.signal(signal.SIGTERM, old)
    assert s["functions"].startswith("in the worker: ") and s["solves"] == 3 and s["failures"] == 0
    assert not [e for e in s["events"] if e["event"] == "worker_lost"]


def _signal_if_there(pid: int, signum: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signum)


def _stopped_worker_wait(params: VehicleParams, send: object) -> tuple[float, float, dict[str, object], object]:
    """Post to a stopped worker, then wait for its plan while `send()` runs 0.3 s later: (the
    wait, the summary's time, the summary, what the wait raised or None)."""
    g = SimtimeGuidance(GuidanceConfig(), NMPCSpec(), params)
    g.ready()
    assert g._worker is not None
    process = g._worker.process
    ref = _window(HoverConfig(type="hover"), 0.0, g.cfg.nmpc)
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    raised: object = None
    try:
        os.kill(process.pid, signal.SIGSTOP)
        g.post(0.0, x, ref, np.zeros(6))
        threading.Timer(0.3, send).start()  # type: ignore[arg-type]
        threading.Timer(2.5, _signal_if_there, (process.pid, signal.SIGCONT)).start()
        t0 = time.monotonic()
        try:
            g.latest(0.01, 10, 0.1)
        except KeyboardInterrupt as e:
            raised = e
        waited = time.monotonic() - t0
        t0 = time.monotonic()
        s = g.summary()
        summary_s = time.monotonic() - t0
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(process.pid, signal.SIGCONT)
        g.close()
    return waited, summary_s, s, raised


@pytest.mark.parametrize("to", ["main thread", "any thread"])
def test_an_interrupt_while_the_worker_hangs_ends_the_wait(params: VehicleParams, to: str) -> None:
    """A Ctrl-C while waiting for a worker that does not answer stops the wait INTERRUPT_GRACE_S
    later, not when the worker answers (2.5 s) nor LOCKSTEP_TIMEOUT_S, and the summary does not
    wait again; also when another thread takes the signal (the main thread, blocking it here,
    sees it between its slices of waiting)."""
    if to == "main thread":
        result = _stopped_worker_wait(params, lambda: signal.pthread_kill(threading.main_thread().ident, signal.SIGINT))
    else:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            result = _stopped_worker_wait(params, lambda: os.kill(os.getpid(), signal.SIGINT))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    waited, summary_s, s, raised = result
    assert isinstance(raised, KeyboardInterrupt)
    assert waited < 0.3 + guidance.INTERRUPT_GRACE_S + 0.8 and summary_s < 1.0
    lost = [e for e in s["events"] if e["event"] == "worker_lost"]
    assert len(lost) == 1 and "interrupted" in lost[0]["detail"] and s["functions"] == guidance.LOST
    assert s["solves"] == 0  # its request was not solved again here: the flight is stopping


def test_an_ignored_interrupt_stays_ignored(params: VehicleParams) -> None:
    """Suite workers ignore SIGINT (the terminal's Ctrl-C is their parent's): the hold leaves an
    ignored signal alone, so the wait goes on and the worker's late answer is read."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        waited, _, s, raised = _stopped_worker_wait(
            params, lambda: signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        )
    finally:
        signal.signal(signal.SIGINT, old)
    assert raised is None and waited > 2.0  # until the worker went on, at 2.5 s
    assert s["functions"].startswith("in the worker: ") and s["solves"] == 1
    assert not [e for e in s["events"] if e["event"] == "worker_lost"]


CIRCLE = CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0, yaw_rad=0.3)


def _fly_guidance(g: SimtimeGuidance, params: VehicleParams, seconds: float, dt: float,
                  window: tuple[int, float] | None = None) -> list[np.ndarray | None]:  # fmt: skip
    """post then latest every control tick, as MPPIController.update does; the plans taken.
    window: the posts' reference window (steps, dt_s); default the NMPC's own grid."""
    x = hover_state(_window(CIRCLE, 0.0, g.cfg.nmpc).pos_w_m[0] + np.array([0.1, -0.1, 0.05]))
    traj = make_trajectory(CIRCLE)
    got = []
    for k in range(round(seconds / dt)):
        t = k * dt
        ref = _window(CIRCLE, t, g.cfg.nmpc) if window is None else ref_window(traj, t, *window)
        g.post(t, x, ref, np.zeros(6))
        got.append(g.latest(t, 10, 0.1))
        x = x.copy()
        x[POS] += 0.001
    return got


@pytest.mark.parametrize(("rate_hz", "latency_s", "dt"), [(100.0, 0.01, 0.01), (50.0, 0.01, 0.02), (50.0, 0.02, 0.01)])
def test_a_latency_of_a_period_or_more_still_gives_plans_and_never_piles_up(
    params: VehicleParams, rate_hz: float, latency_s: float, dt: float
) -> None:
    """The plan due by the next post is taken at that post (it used to be dropped, in the flight's
    process too: no plan was ever used), and the worker has at most one request to answer."""
    runs = {}
    for worker in (True, False):
        g = SimtimeGuidance(GuidanceConfig(rate_hz=rate_hz, latency_s=latency_s, worker=worker), NMPCSpec(), params)
        g.ready()
        try:
            runs[worker] = _fly_guidance(g, params, 1.0, dt)
            s = g.summary()
        finally:
            g.close()
        assert s["solves"] == round(1.0 * rate_hz) and s["failures"] == 0 and s["stale_steps"] == 0
        assert all(p is not None for p in runs[worker][int(np.ceil(latency_s / dt - 1e-9)) :])
    assert all(
        (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
        for a, b in zip(runs[True], runs[False], strict=True)
    )


def test_a_window_that_is_not_the_nmpcs_grid_is_solved_alike_in_the_worker_and_here(params: VehicleParams) -> None:
    """The MPPI's window (41 points at 0.05 s) as the posts carry it: the worker's plans are the
    in-process ones bit for bit, before and after a reset (its RESET frame the window's size), and
    they are the plans of the NMPC's own window only to interpolation's error."""
    runs: dict[bool, list[list[np.ndarray | None]]] = {}
    for worker in (True, False):
        g = SimtimeGuidance(GuidanceConfig(worker=worker), NMPCSpec(), params, window_rows=41)
        g.ready()
        try:
            runs[worker] = [_fly_guidance(g, params, 0.2, 0.01, window=(40, 0.05))]
            g.reset()
            runs[worker].append(_fly_guidance(g, params, 0.2, 0.01, window=(40, 0.05)))
            s = g.summary()
        finally:
            g.close()
        assert s["solves"] == 20 and s["failures"] == 0, s["events"]
        assert not [e for e in s["events"] if e["event"] == "worker_lost"]
    for a, b in zip(runs[True][0] + runs[True][1], runs[False][0] + runs[False][1], strict=True):
        assert (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
    assert all(np.array_equal(a, b) for a, b in zip(runs[True][0][1:], runs[True][1][1:], strict=True))  # type: ignore[arg-type]
    g = SimtimeGuidance(GuidanceConfig(worker=False), NMPCSpec(), params)
    try:
        own = _fly_guidance(g, params, 0.2, 0.01)
    finally:
        g.close()
    assert all(np.abs(a - b).max() < 0.05 for a, b in zip(own[1:], runs[False][0][1:], strict=True))  # type: ignore[operator]
    assert any(not np.array_equal(a, b) for a, b in zip(own[1:], runs[False][0][1:], strict=True))  # type: ignore[arg-type]


def test_a_lost_workers_request_is_solved_here_as_it_was_posted(
    params: VehicleParams, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With latency_s a guidance period, a request's answer is read at the next post, after that
    post's window was packed: the lost worker's request is solved here from its own window."""
    cfg = GuidanceConfig(rate_hz=50.0, latency_s=0.02)
    g = SimtimeGuidance(cfg, NMPCSpec(), params)
    g.ready()
    assert g._worker is not None
    read = g._worker._read

    def lost_at_the_third(seq: int, timeout_s: float) -> tuple[float, float, np.ndarray, str]:
        if seq == 3:  # the request posted at 0.04: its answer never comes
            raise guidance.WorkerLost("no answer (the test's)")
        return read(seq, timeout_s)

    monkeypatch.setattr(g._worker, "_read", lost_at_the_third)
    traj = make_trajectory(CIRCLE)
    x = hover_state(_window(CIRCLE, 0.0, cfg.nmpc).pos_w_m[0])
    try:
        for t in (0.0, 0.02, 0.04):
            g.post(t, x, ref_window(traj, t, 20, 0.1), np.zeros(6))
        g.post(0.06, x, ref_window(traj, 0.06, 20, 0.1), np.zeros(6))  # reads 0.04's answer: lost
        got = g.latest(0.06, 20, 0.1)
        s = g.summary()
    finally:
        g.close()
    assert [e["event"] for e in s["events"]] == ["worker_lost"]
    cold = make_nmpc(NMPCSpec(), params)  # the flight's process solves cold after the loss
    want = cold.solve(x, reference_states(ref_window(traj, 0.04, 20, 0.1), params.gravity_mps2), np.zeros(6),
                      elapsed_s=0.02)  # fmt: skip
    assert got is not None and np.array_equal(got, shift_plan(Plan(0.04, want.u, 0.1), 0.06, 20, 0.1))


def test_a_simtime_latency_longer_than_a_period_is_refused() -> None:
    with pytest.raises(ValueError, match=r"latency_s 0\.03 is longer than a guidance period"):
        GuidanceConfig(rate_hz=50.0, latency_s=0.03)
    GuidanceConfig(mode="realtime", rate_hz=50.0, latency_s=0.03)  # realtime: latency_s is not used


def test_what_the_solver_prints_does_not_reach_the_answers(params: VehicleParams) -> None:
    """IPOPT prints its banner on stdout at its first solve: the worker's answers have a pipe of
    their own, so its plans are the in-process ones."""
    runs = {}
    for worker in (True, False):
        g = SimtimeGuidance(GuidanceConfig(worker=worker), NMPCSpec(solver="ipopt"), params)
        try:
            runs[worker] = _fly_guidance(g, params, 0.1, 0.01)
            s = g.summary()
        finally:
            g.close()
        assert s["solves"] == 5 and s["failures"] == 0, s["events"]
        assert not [e for e in s["events"] if e["event"] == "worker_lost"]
    assert all(a is not None and np.array_equal(a, b) for a, b in zip(runs[True][1:], runs[False][1:], strict=True))


def test_a_worker_that_does_not_start_is_replaced_before_the_flight(
    params: VehicleParams, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "executable", "/bin/false")  # the worker's interpreter exits at once
    g = SimtimeGuidance(GuidanceConfig(), NMPCSpec(), params)
    monkeypatch.undo()
    g.ready()
    try:
        s = g.summary()
        assert g.nmpc is not None and s["functions"].endswith("in the flight's process (the worker was lost)")
        assert [e["event"] for e in s["events"]] == ["worker_lost"] and "exited with code 1" in s["events"][0]["detail"]
        assert all(p is not None for p in _fly_guidance(g, params, 0.1, 0.01)[1:])
    finally:
        g.close()


def test_the_simtime_worker_flies_the_in_process_flight_bit_for_bit(root: Path, tmp_path: Path) -> None:
    """The same last bits need the same BLAS threads: the worker's one, and the one cli.py sets.
    The in-process flight is the benchmark fixture (BENCHMARKS.md's comparison): the scenario but
    for `worker: false`."""
    scenario = root / "scenarios" / "star_composite_sa_mppi.yaml"
    fixture = root / "fixtures" / "scenarios" / "star_composite_sa_mppi_in_process.yaml"
    a, b = (yaml.safe_load(p.read_text()) for p in (scenario, fixture))
    assert b["controller"]["nmpc_guidance"].pop("worker") is False
    for d in (a, b):
        del d["name"], d["description"]
    assert a == b
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    # both flights at once (simulated time: what they fly does not depend on the machine's load)
    runs = {
        worker: subprocess.Popen(
            [sys.executable, "-m", "cli", "run", str(scn), "--duration", "2", "--out", str(tmp_path / worker), "-q"],
            cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        for worker, scn in (("true", scenario), ("false", fixture))
    }
    out = {}
    try:
        for worker, proc in runs.items():
            text, _ = proc.communicate(timeout=300)
            assert proc.returncode in (0, 1), text
            out[worker] = (tmp_path / worker / "trajectory.csv").read_bytes()
            info = json.loads((tmp_path / worker / "summary.json").read_text())["controller_info"]["guidance"]
            assert info["solves"] == 100 and info["failures"] == 0
            assert info["functions"].startswith("in the worker") == (worker == "true")
    finally:
        for proc in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert out["true"] == out["false"]


WRITER = """
import sys, time
import numpy as np
from controller.shm import SharedSlot
slot = SharedSlot(int(sys.argv[2]), sys.argv[1])
buf = np.zeros(slot.n)
end = time.monotonic() + float(sys.argv[3])
k = 0
while time.monotonic() < end:
    k += 1
    buf[:] = k
    slot.write(buf)
slot.close()
"""


def test_shared_slot_never_delivers_a_torn_sequence() -> None:
    n = 20000  # large enough that a copy takes a while
    slot = SharedSlot(n)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, slot.name, str(n), "2.0"])
    out = np.zeros(n)
    reads, last_seq, deadline = 0, 0, time.monotonic() + 10.0
    try:
        while time.monotonic() < deadline and (proc.poll() is None or reads == 0):
            seq = slot.try_read(out)
            if seq is None or seq == 0:
                continue
            assert np.all(out == out[0]), "torn read"
            assert seq >= last_seq and out[0] == seq  # the payload is the write it claims to be
            last_seq = seq
            reads += 1
    finally:
        proc.wait(timeout=10)
        slot.close()
    assert proc.returncode == 0
    assert reads > 100 and last_seq > 100


def _realtime_run(root: Path, fault: str) -> FlightLog:
    from controller.registry import CONTROLLERS, BuildContext
    from harness.core import ExitStatus
    from harness.runner import run_scenario
    from harness.scenario_io import apply_overrides, load_scenario

    loaded = load_scenario(root / "scenarios" / "circle_nominal.yaml")
    loaded = apply_overrides(loaded, duration_s=6.0)[0]
    cfg = CONTROLLERS["sa_mppi"].config.model_validate(
        {"type": "sa_mppi", "nmpc_guidance": {"mode": "realtime", "rate_hz": 25, "hang_timeout_s": 0.5}}
    )
    ctrl = CONTROLLERS["sa_mppi"].build(cfg, BuildContext(loaded.vehicle, 0.01, "cpu", 0))
    pid = ctrl.guidance.process.pid  # type: ignore[attr-defined]

    def inject() -> None:
        # wait until the process has published (startup), then strike
        deadline = time.monotonic() + 20
        while ctrl.guidance.stats.solves < 5 and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.05)
        os.kill(pid, signal.SIGKILL if fault == "crash" else signal.SIGSTOP)
        struck.append(time.monotonic())

    struck: list[float] = []
    threading.Thread(target=inject, daemon=True).start()
    log = run_scenario(loaded, controller=ctrl)
    if fault == "hang":
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert log.exit_status is ExitStatus.COMPLETED
    assert len(log.t_s) == 600 and struck, "the fault was never injected"
    return log


@pytest.mark.parametrize("fault", ["crash", "hang"])
def test_a_guidance_process_fault_never_stops_the_flight(root: Path, fault: str) -> None:
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.record import summary_dict
    from harness.scenario import Gates

    log = _realtime_run(root, fault)
    metrics = compute_metrics(log)
    summary = summary_dict(log, metrics, judge(metrics, Gates()), 6.0)
    g = summary["guidance"]
    assert set(g) >= {"rate_hz", "solve_ms", "age_ms", "failures", "restarts"}
    assert g["mode"] == "realtime" and g["restarts"] >= 1
    kinds = [e["event"] for e in g["events"]]
    assert fault in kinds and "restart" in kinds
    assert g["solves"] > 5 and g["solve_ms"]["median"] is not None and g["age_ms"]["median"] is not None
    assert not summary["crashed"]


def _cli_run(root: Path, out: Path, *args: str) -> dict[str, object]:
    import json

    from typer.testing import CliRunner

    from cli import app

    result = CliRunner().invoke(app, ["run", *args, "--out", str(out), "-q"])
    assert result.exit_code in (0, 1), result.output
    return json.loads((out / "summary.json").read_text())


def test_simtime_runs_with_one_seed_are_identical(root: Path, tmp_path: Path) -> None:
    scn = str(root / "scenarios" / "circle_wind.yaml")
    for name in ("a", "b"):
        _cli_run(root, tmp_path / name, scn, "--controller", "sa_mppi", "--duration", "2")
    a = (tmp_path / "a" / "trajectory.csv").read_bytes()
    assert a == (tmp_path / "b" / "trajectory.csv").read_bytes()
    _cli_run(root, tmp_path / "c", scn, "--controller", "sa_mppi", "--duration", "2", "--seed", "8")
    assert a != (tmp_path / "c" / "trajectory.csv").read_bytes()


def test_guidance_off_from_yaml(tmp_path: Path) -> None:
    from harness.scenario_io import load_scenario

    f = tmp_path / "s.yaml"
    f.write_text("name: s\nduration_s: 1\ntrajectory: {type: star}\ncontroller: {type: sa_mppi, guidance: off}\n")
    assert load_scenario(f).scenario.controller.guidance == "off"  # type: ignore[attr-defined]


def test_sa_mppi_with_guidance_beats_it_without_on_the_star(root: Path, tmp_path: Path) -> None:
    """Paper Fig. 6: the ablation of the asynchronous guidance."""
    on = tmp_path / "on.yaml"
    off = tmp_path / "off.yaml"
    base = (root / "scenarios" / "star_nominal.yaml").read_text()
    on.write_text(base.replace("controller: {type: px4_pid}", "controller: {type: sa_mppi}"))
    off.write_text(base.replace("controller: {type: px4_pid}", "controller: {type: sa_mppi, guidance: off}"))
    s_on = _cli_run(root, tmp_path / "r_on", str(on))
    s_off = _cli_run(root, tmp_path / "r_off", str(off))
    assert s_on["controller_info"]["guidance"]["active"] is True  # type: ignore[index]
    assert s_off["controller_info"]["guidance"]["active"] is False  # type: ignore[index]
    assert not s_on["crashed"]
    assert s_on["mae_m"] < 0.7 * s_off["mae_m"], (s_on["mae_m"], s_off["mae_m"])  # type: ignore[operator]


def test_the_realtime_guidance_refuses_a_window_short_of_its_horizon(params: VehicleParams) -> None:
    """The process's post takes the NMPC's horizon too; a refused window posts nothing (the next
    post is not put off a period)."""
    from controller.guidance import RealtimeGuidance

    g = RealtimeGuidance(GuidanceConfig(mode="realtime", rate_hz=50.0), NMPCSpec(), params, window_rows=11)
    try:
        traj = make_trajectory(CIRCLE)
        x = hover_state(np.array([0.0, 0.0, 1.0]))
        short = r"cover 0\.000 to 1\.900 s after the request; the guidance's NMPC needs 0 to 2\.000 s"
        with pytest.raises(ValueError, match=short):
            g.post(0.0, x, ref_window(traj, 0.0, 10, 0.19), np.zeros(6))
        assert g.due(0.0)
        g.post(0.0, x, ref_window(traj, 0.0, 10, 0.2), np.zeros(6))
        assert not g.due(0.0)
    finally:
        g.close()


def test_realtime_failed_solves_are_counted_and_ignored(params: VehicleParams) -> None:
    from controller.guidance import RealtimeGuidance

    g = RealtimeGuidance(GuidanceConfig(mode="realtime", rate_hz=50.0), NMPCSpec(), params)
    try:
        hover = HoverConfig(type="hover")
        bad = hover_state(np.array([0.0, 0.0, 1.0]))
        bad[4] = np.nan
        deadline = time.monotonic() + 20.0
        t = 0.0
        while g.stats.failures == 0 and time.monotonic() < deadline:
            g.post(t, bad, _window(hover, t, g.cfg.nmpc), np.zeros(6))
            assert g.latest(t, 10, 0.1) is None  # never a plan from a failed solve
            time.sleep(0.02)
            t += 0.02
        assert g.stats.failures >= 1 and g.stats.restarts == 0
        assert any(e["event"] == "failed_solve" for e in g.stats.events)
        good = hover_state(np.array([0.0, 0.0, 1.0]))
        deadline = time.monotonic() + 10.0
        plan = None
        while plan is None and time.monotonic() < deadline:
            g.post(t, good, _window(hover, t, g.cfg.nmpc), np.zeros(6))
            time.sleep(0.02)
            t += 0.02
            plan = g.latest(t, 10, 0.1)
        assert plan is not None and plan.shape == (10, 4)
    finally:
        g.close()


def test_the_realtime_process_takes_a_window_that_is_not_the_nmpcs_grid(params: VehicleParams) -> None:
    """The realtime process sized for the MPPI's window (41 points at 0.05 s): plans, no failure."""
    from controller.guidance import RealtimeGuidance

    g = RealtimeGuidance(GuidanceConfig(mode="realtime", rate_hz=50.0), NMPCSpec(), params, window_rows=41)
    traj = make_trajectory(CIRCLE)
    try:
        deadline, t, plan = time.monotonic() + 20.0, 0.0, None
        while plan is None and time.monotonic() < deadline:
            # the state on the circle at t: a loaded machine's first plan may come seconds in,
            # and a state left at t = 0 would then be a catch-up manoeuvre, not the circle's plan
            w = ref_window(traj, t, 40, 0.05)
            x = hover_state(w.pos_w_m[0], float(w.yaw_rad[0]))
            x[3:6] = w.vel_w_mps[0]
            g.post(t, x, w, np.zeros(6))
            time.sleep(0.02)
            t += 0.02
            plan = g.latest(t, 10, 0.1)
        s = g.summary()
    finally:
        g.close()
    assert plan is not None and plan.shape == (10, 4) and np.isfinite(plan).all()
    assert s["failures"] == 0 and s["restarts"] == 0, s["events"]
    # the circle's first plan: thrust near hover, not a garbled request's
    assert np.abs(plan[:, 0] - params.hover_thrust_n).max() < 0.5 * params.hover_thrust_n


def test_ctrl_c_in_a_guided_flight_keeps_the_worker_and_what_was_flown(root: Path, tmp_path: Path) -> None:
    """A terminal's Ctrl-C reaches the whole process group: the worker ignores it (the flight
    ends it), so the interrupted flight's summary counts every solve and no lost worker."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "run", str(root / "scenarios" / "star_composite_sa_mppi.yaml"), "--duration",
         "60", "--out", str(out), "-q"],
        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        # the build (the worker started; on a clean machine, CI's first use of the caches, the engine's
        # kernels and the worker's functions compiled) ends with --out made, just before the flight:
        # the Ctrl-C lands in the flight, after 2 s of it, however long the build took
        deadline = time.monotonic() + 240.0
        while time.monotonic() < deadline and not out.is_dir() and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(2.0)
        with contextlib.suppress(ProcessLookupError):  # ended before (its output says why, below)
            os.killpg(proc.pid, signal.SIGINT)
        text, _ = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, text
    s = json.loads((out / "summary.json").read_text())
    g = s["controller_info"]["guidance"]
    assert s["exit_status"] == "interrupted" and s["flown_s"] > 0.2
    assert g["functions"].startswith("in the worker: ") and g["failures"] == 0
    assert not [e for e in g["events"] if e["event"] == "worker_lost"]
    assert abs(g["solves"] - 50 * s["flown_s"]) <= 2  # every posted solve answered and counted
