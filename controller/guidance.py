"""Asynchronous NMPC guidance (paper IV-B): U_aux for the informed sampling of Eq. (9).

Two modes, chosen in the scenario (`nmpc_guidance.mode`):

- `simtime` (deterministic, for CI): the NMPC is solved in this process in lockstep with the
  simulated clock at `rate_hz`, and each result becomes available `latency_s` of simulated time
  after the state it was solved from. Runs with one seed are identical.
- `realtime`: the NMPC runs in its own OS process at `rate_hz` on the wall clock. The control
  loop posts its latest (t, state, reference, sigma_hat) into a shared-memory slot and takes the
  latest published plan from another; it never waits on the process. A process that dies is
  restarted; one that stops beating for `hang_timeout_s` is killed and restarted; a failed solve
  is counted and its result ignored.

Either way the control loop takes the latest plan, shifted by its age (t - t_solve), and ignores
one older than `max_age_s` (then it samples around its nominal only).
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from controller.guidance_worker import (
    ANSWER_MAGIC,
    LOCKSTEP_HEAD,
    REALTIME_HEAD,
    RESET,
    SOLVE,
    lockstep_answer_bytes,
    lockstep_request_size,
    pack_problem,
    request_size,
    result_size,
    write_all,
)
from controller.nmpc import WINDOW_COLS, NMPCConfig, NMPCSpec, make_nmpc, pack_window, reference_grid_s, window_states
from controller.shm import SharedSlot
from harness.core import (
    NU,
    NX,
    Array,
    Constraints,
    RateLoop,
    RefWindow,
    StrictModel,
    TrackingCost,
    VehicleParams,
    percentiles,
)

MAX_EVENTS = 50
LOCKSTEP_TIMEOUT_S = 30.0  # simtime worker: an answer later than this is a lost worker
INTERRUPT_GRACE_S = 1.0  # simtime worker: after a Ctrl-C, how long its answer is still waited for


class GuidanceConfig(StrictModel):
    mode: Literal["simtime", "realtime"] = "simtime"
    rate_hz: float = Field(50.0, ge=1.0, le=200.0, description="NMPC solves a second (paper: 20 to 50 Hz)")
    latency_s: float = Field(0.01, ge=0.0, description="simtime: when a solve's result becomes available")
    max_age_s: float = Field(0.3, gt=0.0, description="older plans are ignored")
    worker: bool = Field(
        True,
        description="simtime: solve in a worker process beside the flight, in lockstep (the in-process plans "
        "bit for bit; the flight's steps go on while it solves, and wait only for a plan due before it is "
        "done); false: in the flight's process",
    )
    hang_timeout_s: float = Field(1.0, gt=0.0, description="realtime: no heartbeat this long -> restart")
    startup_grace_s: float = Field(15.0, gt=0.0, description="realtime: time a new process has to beat")
    nmpc: NMPCConfig = Field(default_factory=NMPCConfig)

    @model_validator(mode="after")
    def _latency_within_a_period(self) -> GuidanceConfig:
        # one NMPC solves one request at a time: a result later than the next request's would
        # always be superseded before it is due, and no plan would ever be used
        if self.mode == "simtime" and self.latency_s > 1.0 / self.rate_hz + 1e-12:
            period = 1.0 / self.rate_hz
            raise ValueError(
                f"latency_s {self.latency_s:g} is longer than a guidance period (1 / rate_hz = {period:g} s): "
                "every plan would be superseded before it is due; lower latency_s or rate_hz"
            )
        return self


@dataclass
class GuidanceStats:
    mode: str
    rate_hz: float
    solve_ms: list[float] = field(default_factory=list)
    age_ms: list[float] = field(default_factory=list)
    solves: int = 0
    failures: int = 0
    restarts: int = 0
    used: int = 0
    stale: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)
    functions: str = ""  # the NMPC's model functions: "c" (compiled) or "interpreted (why)"

    def event(self, t_s: float, kind: str, detail: str = "") -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append({"t_s": round(t_s, 4), "event": kind, "detail": detail})

    def summary(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "rate_hz": self.rate_hz,
            "solves": self.solves,
            "solve_ms": percentiles(self.solve_ms, (50, 99)),
            "age_ms": percentiles(self.age_ms, (50,)),
            "used_steps": self.used,
            "stale_steps": self.stale,
            "failures": self.failures,
            "restarts": self.restarts,
            "functions": self.functions,
            "events": self.events,
        }


@dataclass(frozen=True)
class Plan:
    """An NMPC solution: inputs u (N_aux, nu) from t_s on, dt_s apart."""

    t_s: float
    u: Array
    dt_s: float


def shift_plan(plan: Plan, t_s: float, steps: int, dt_s: float) -> Array:
    """The plan's inputs at t_s + j dt_s, j < steps (linear interpolation, held past its end)."""
    idx = (t_s - plan.t_s + dt_s * np.arange(steps)) / plan.dt_s
    grid = np.arange(len(plan.u))
    return np.column_stack([np.interp(idx, grid, plan.u[:, c]) for c in range(plan.u.shape[1])])


def _use(
    plan: Plan | None, t_s: float, steps: int, dt_s: float, max_age_s: float, stats: GuidanceStats
) -> Array | None:
    if plan is None:
        return None
    age = t_s - plan.t_s
    if age > max_age_s or age < -1e-9:
        stats.stale += 1
        return None
    stats.used += 1
    stats.age_ms.append(age * 1e3)
    return shift_plan(plan, t_s, steps, dt_s)


def _stderr_tail(stderr: Any) -> str:
    """": " and the last line a guidance process wrote to its stderr file, or ""."""
    with contextlib.suppress(OSError, ValueError):
        stderr.seek(0)
        lines = stderr.read().decode(errors="replace").strip().splitlines()
        return f": {lines[-1][-200:]}" if lines else ""
    return ""


class WorkerLost(Exception):
    """The simtime worker died, closed its output, garbled an answer or stopped answering."""


HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _SignalHold:
    """SIGINT (a terminal's Ctrl-C, `_thread.interrupt_main`) and SIGTERM (which the runner turns
    into an exception while flying) held while a request or an answer is between the worker's
    pipes and the bookkeeping: one that landed just after an answer was read lost that answer
    (the flight's summary then waited LOCKSTEP_TIMEOUT_S for it and dropped the worker). A held
    signal is passed, when the outermost block ends, to the Python handler it displaced (Python's
    default raises KeyboardInterrupt); `at` tells a wait for an answer to give up
    INTERRUPT_GRACE_S after it. Only a Python handler is displaced: an ignored signal stays ignored
    and a default or foreign one is left as it is. Reentrant; in the main thread only (signal
    handlers run there: no other thread is interrupted)."""

    def __init__(self) -> None:
        self.at: float | None = None  # when the first held signal arrived
        self._depth = 0
        self._displaced: dict[int, Any] = {}
        self._held: list[int] = []

    def __enter__(self) -> _SignalHold:
        if self._depth == 0 and threading.current_thread() is threading.main_thread():
            self.at, self._held = None, []
            try:
                for signum in HELD_SIGNALS:
                    current = signal.getsignal(signum)
                    if callable(current):
                        self._displaced[signum] = current
                        signal.signal(signum, self._hold)
            except BaseException:  # a signal between the two calls: put back what was swapped
                self._restore()
                self._displaced = {}
                raise
        self._depth += 1
        return self

    def _hold(self, signum: int, frame: Any) -> None:
        if self.at is None:
            self.at = time.monotonic()
        if signum not in self._held:
            self._held.append(signum)

    def _restore(self) -> None:
        for signum, handler in self._displaced.items():
            signal.signal(signum, handler)

    def __exit__(self, *exc: object) -> None:
        self._depth -= 1
        if self._depth or not self._displaced:
            return
        displaced, held = self._displaced, self._held
        self._displaced, self._held, self.at = {}, [], None
        for signum, handler in displaced.items():
            signal.signal(signum, handler)
        for signum in held:  # in the order they came; the first that raises ends the block
            displaced[signum](signum, None)


class _LockstepWorker:
    """The client side of `controller.guidance_worker --lockstep`: frames over its stdin and its
    answer pipe (its stdout; what the solver libraries print goes to its stderr)."""

    def __init__(self, spec: NMPCSpec, params: VehicleParams, hold: _SignalHold, n_win: int) -> None:
        self.n_aux = spec.horizon_steps
        self._hold = hold
        self._req = np.zeros(lockstep_request_size(n_win), dtype="<f8")
        self._answer = bytearray(lockstep_answer_bytes(self.n_aux))
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - open for the process's lifetime
        # its own session: a terminal's Ctrl-C is the flight's to handle (it ends the worker by
        # closing its input; a flight that dies closes it too)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "controller.guidance_worker", "--lockstep", spec.model_dump_json(),
             params.model_dump_json(), str(n_win)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, env=_worker_env(), bufsize=0,
            start_new_session=True,
        )  # fmt: skip
        self.hello: str | None = None

    def send(self, command: float, seq: int, t_s: float, elapsed_s: float | None, x0: Array, rows: Array,
             sigma: Array) -> None:  # fmt: skip
        b = self._req
        b[0], b[1], b[2], b[3] = command, seq, t_s, np.nan if elapsed_s is None else elapsed_s
        pack_problem(b, LOCKSTEP_HEAD, x0, rows, sigma)
        try:
            assert self.process.stdin is not None
            write_all(self.process.stdin, b.data.cast("B"))
        except (BrokenPipeError, OSError) as e:
            raise WorkerLost(f"writing to it: {e}{self._stderr_tail()}") from e

    def wait_hello(self, timeout_s: float) -> str:
        """The worker's first frame (its NMPC's model functions), once it has started."""
        if self.hello is None:
            self.hello = self._read(0, timeout_s)[3]
        return self.hello

    def receive(self, seq: int, timeout_s: float) -> tuple[float, float, Array, str]:
        """The answer to request seq: (solve_ms, ok, u (N, nu), status)."""
        self.wait_hello(timeout_s)
        return self._read(seq, timeout_s)

    def _read(self, seq: int, timeout_s: float) -> tuple[float, float, Array, str]:
        assert self.process.stdout is not None
        fd, view, got = self.process.stdout.fileno(), memoryview(self._answer), 0
        deadline = time.monotonic() + timeout_s
        while got < len(view):
            at = self._hold.at
            limit = deadline if at is None else min(deadline, at + INTERRUPT_GRACE_S)
            # in slices, so that an interrupt the main thread sees late (its signal taken by
            # another thread) is still noticed; what is in the pipe is read before giving up
            if not select.select([fd], [], [], max(0.0, min(limit - time.monotonic(), 0.05)))[0]:
                if time.monotonic() < limit:
                    continue
                if at is not None and limit < deadline:
                    raise WorkerLost(f"interrupted, and no answer {INTERRUPT_GRACE_S:g} s after it")
                raise WorkerLost(f"no answer in {timeout_s:g} s")
            chunk = os.read(fd, len(view) - got)
            if not chunk:  # its output closed: its exit code follows (EOF can come before the exit)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.process.wait(timeout=1.0)
                code = self.process.poll()
                raise WorkerLost(f"it exited{'' if code is None else f' with code {code}'}{self._stderr_tail()}")
            view[got : got + len(chunk)] = chunk
            got += len(chunk)
        head = np.frombuffer(self._answer, dtype="<f8", count=4 + self.n_aux * NU)
        if head[0] != ANSWER_MAGIC or head[1] != seq:
            raise WorkerLost(f"a garbled answer (expected request {seq}, got {head[:2].tolist()})")
        status = bytes(self._answer[8 * len(head) :]).rstrip(b"\0").decode(errors="replace")
        return float(head[2]), float(head[3]), head[4:].reshape(self.n_aux, NU).copy(), status

    def _stderr_tail(self) -> str:
        return _stderr_tail(self._stderr)

    def close(self) -> None:
        """End the worker (it ends at the end of its input) without waiting for its interpreter
        to exit (about 0.1 s, inside the flight's time): a thread reaps it, or kills one still
        there after 2 s."""
        with contextlib.suppress(OSError):
            if self.process.stdin is not None:
                self.process.stdin.close()
        with contextlib.suppress(OSError):
            if self.process.stdout is not None:
                self.process.stdout.close()
        self._stderr.close()
        threading.Thread(target=_reap, args=(self.process,), name="sampi-guidance-reap", daemon=True).start()


def _reap(process: subprocess.Popen[bytes]) -> None:
    try:
        process.wait(timeout=2.0)
    except subprocess.TimeoutExpired:
        process.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=2.0)


_REMOTE = object()  # a pending plan still in the worker
WAITING = "in the worker (not answered yet)"
LOST = "in the flight's process (the worker was lost)"


class SimtimeGuidance:
    """The NMPC in lockstep with simulated time (deterministic).

    A solve posted at t is the plan from t + latency_s on: the first latest() at or after then
    takes it, and so does the next post() (when latency_s is a control period or more); a post
    supersedes a pending plan that is not due yet (a failed solve leaves no plan: the one in use
    stays). With `worker` (the default) the solves run in a worker process
    (`controller.guidance_worker --lockstep`): each request is sent at its post and its answer
    read when the plan is due or at the next post, so at most one request is ever unanswered and
    the flight's steps in between run while it solves (a plan due before the solve is done is
    waited for: `sampi bench flight`'s guidance part); the worker solves the same requests in
    the same order from the same warm starts, so its plans are the in-process ones bit for bit
    (with the same BLAS threads: one). A worker that dies, garbles an answer or does not answer in
    LOCKSTEP_TIMEOUT_S is replaced by an in-process solver for the rest of the flight (the event
    `worker_lost`; the first solve after it starts cold). A Ctrl-C or a SIGTERM is held while a
    request or an answer is in flight (handled once it is counted); one while waiting for a worker
    that does not answer gives it up INTERRUPT_GRACE_S later, without solving its request here.

    post() takes the controller's reference window (its first window_rows points; default: the
    NMPC's own N+1); the NMPC's reference states are made from it where it is solved (the worker),
    not in the flight's process."""

    def __init__(self, cfg: GuidanceConfig, spec: NMPCSpec, params: VehicleParams,
                 window_rows: int | None = None) -> None:  # fmt: skip
        self.cfg = cfg
        self.spec = spec
        self.params = params
        self.period_s = 1.0 / cfg.rate_hz
        self.dt_s = spec.horizon_s / spec.horizon_steps
        self._rows = np.zeros((window_rows or spec.horizon_steps + 1, WINDOW_COLS))  # the window, packed at a post
        self._grid_s = reference_grid_s(spec)
        self.stats = GuidanceStats("simtime", cfg.rate_hz)
        self.nmpc: Any = None
        self._worker: _LockstepWorker | None = None
        self._hold = _SignalHold()
        self._seq = 0
        if cfg.worker:
            import casadi  # noqa: F401 - a missing CasADi fails here, as in-process, not in the worker

            try:
                self._worker = _LockstepWorker(spec, params, self._hold, len(self._rows))
                self.stats.functions = WAITING
            except OSError as e:  # no process here: solve in this one
                self.stats.event(0.0, "worker_lost", f"simtime guidance worker did not start: {e}")
        if self._worker is None:
            self._in_process()
        self._last_request: tuple[float, float | None, Array, Array, Array] | None = None
        self._next_t = 0.0
        self._last_solve_t: float | None = None
        self._pending: tuple[float, Any] | None = None  # (available at, Plan | None | _REMOTE)
        self._plan: Plan | None = None

    def ready(self) -> None:
        """Wait for the worker to have started (its imports, its NMPC built): the controller calls
        it once its own build is done, so that no control step pays for it."""
        if self._worker is not None:
            try:
                self.stats.functions = f"in the worker: {self._worker.wait_hello(self.cfg.startup_grace_s)}"
            except WorkerLost as e:
                self._lose(0.0, e)
                self._solver()

    def _in_process(self) -> None:
        self.nmpc = make_nmpc(self.spec, self.params)
        functions = getattr(self.nmpc, "functions", "nlpsol")
        self.stats.functions = f"{functions}, {LOST}" if self.stats.functions == LOST else functions

    def reset(self) -> None:
        with self._held():
            self._reset()

    def _held(self) -> contextlib.AbstractContextManager[Any]:
        """Interrupts held while the worker has a request or an answer in flight."""
        return self._hold if self._worker is not None else contextlib.nullcontext()

    def _reset(self) -> None:
        self._answer_all(self._last_request[0] if self._last_request else 0.0, resolve=False)
        if self._worker is not None and self._last_request is not None:  # the worker solved since
            self._seq += 1
            try:
                self._worker.send(RESET, self._seq, 0.0, None, np.zeros(NX), np.zeros_like(self._rows), np.zeros(6))
            except WorkerLost as e:
                self._lose(0.0, e)
        if self.nmpc is not None:
            self.nmpc.reset()
        self._next_t = 0.0
        self._last_solve_t = None
        self._last_request = None
        self._pending = None
        self._plan = None

    def due(self, t_s: float) -> bool:
        """Whether post() would solve now (the caller can skip building the reference)."""
        return t_s + 1e-9 >= self._next_t

    def post(self, t_s: float, state: Array, ref: RefWindow, sigma_hat: Array) -> None:
        if not self.due(t_s):
            return
        pack_window(self._rows, ref, t_s, self.spec.horizon_s)  # it refuses a window short of the horizon
        with self._held():
            self._post(t_s, state, self._rows, sigma_hat)

    def _reference(self, rows: Array) -> Array:
        """(N+1, nx) the NMPC's reference states from a window's rows, for a solve here."""
        return window_states(rows, self._grid_s, self.params.gravity_mps2)

    def _post(self, t_s: float, state: Array, rows: Array, sigma_hat: Array) -> None:
        while self._next_t <= t_s + 1e-9:
            self._next_t += self.period_s
        self._take_pending(t_s, superseded=True)
        elapsed = None if self._last_solve_t is None else t_s - self._last_solve_t
        self._last_solve_t = t_s
        if self._worker is not None:
            # kept to be solved here if the worker is lost before it answers
            self._last_request = (t_s, elapsed, state.copy(), rows.copy(), sigma_hat.copy())
            self._seq += 1
            try:
                self._worker.send(SOLVE, self._seq, t_s, elapsed, state, rows, sigma_hat)
                self._pending = (t_s + self.cfg.latency_s, _REMOTE)
                return
            except WorkerLost as e:
                self._lose(t_s, e)
        sol = self._solver().solve(state, self._reference(rows), sigma_hat, elapsed_s=elapsed)
        self._pending = (t_s + self.cfg.latency_s, self._count(t_s, sol.solve_ms, sol.ok, sol.u, sol.status))

    def _take_pending(self, t_s: float, superseded: bool = False) -> None:
        """The pending plan, when it is due at t_s, becomes the plan in use; at a post (superseded)
        one not due is dropped (its answer read and counted all the same)."""
        if self._pending is None:
            return
        due = t_s + 1e-9 >= self._pending[0]
        if not (due or superseded):
            return
        if self._pending[1] is _REMOTE:
            self._answer_all(t_s, resolve=due)
        if due and self._pending[1] is not None:
            self._plan = self._pending[1]
        self._pending = None

    def _count(self, t_s: float, solve_ms: float, ok: bool, u: Array, status: str) -> Plan | None:
        """A solve's statistics, and its plan (None when it failed)."""
        self.stats.solves += 1
        self.stats.solve_ms.append(solve_ms)
        if not ok:
            self.stats.failures += 1
            self.stats.event(t_s, "failed_solve", status)
            return None
        return Plan(t_s, u, self.dt_s)

    def _answer_all(self, t_s: float, resolve: bool) -> None:
        """Read the worker's answer to the unanswered request (there is at most one: the last,
        whose plan is pending), count it and resolve the pending plan with it; a lost worker's
        request is solved here (resolve)."""
        if self._worker is None or self._pending is None or self._pending[1] is not _REMOTE:
            return
        assert self._last_request is not None
        t_req = self._last_request[0]
        with self._hold:
            try:
                solve_ms, ok, u, status = self._worker.receive(self._seq, LOCKSTEP_TIMEOUT_S)
            except WorkerLost as e:
                self._lose(t_s, e, resolve and self._hold.at is None)  # interrupted: no solve here
                return
            if self.stats.functions == WAITING:
                self.stats.functions = f"in the worker: {self._worker.hello}"
            self._pending = (self._pending[0], self._count(t_req, solve_ms, ok > 0.5, u, status))

    def _lose(self, t_s: float, error: WorkerLost, resolve: bool = True) -> None:
        """The worker is gone: solve in this process from now on; the unanswered request again
        (resolve) when its plan is still to come."""
        assert self._worker is not None
        self.stats.event(t_s, "worker_lost", f"simtime guidance worker: {error}; solving in the flight's process")
        self._worker.close()
        self._worker = None
        self.stats.functions = LOST
        if self._pending is not None and self._pending[1] is _REMOTE:
            plan = None
            if resolve and self._last_request is not None:
                t_req, elapsed, x0, rows, sigma = self._last_request
                sol = self._solver().solve(x0, self._reference(rows), sigma, elapsed_s=elapsed)
                plan = self._count(t_req, sol.solve_ms, sol.ok, sol.u, sol.status)
            self._pending = (self._pending[0], plan)

    def _solver(self) -> Any:
        """The in-process NMPC, built when first needed."""
        if self.nmpc is None:
            self._in_process()
        return self.nmpc

    def latest(self, t_s: float, steps: int, dt_s: float) -> Array | None:
        self._take_pending(t_s)
        return _use(self._plan, t_s, steps, dt_s, self.cfg.max_age_s, self.stats)

    def summary(self) -> dict[str, Any]:
        """The statistics, with the worker's unread answer counted (a lost worker's request is
        not solved again: no plan is waited for)."""
        self._answer_all(self._last_request[0] if self._last_request else 0.0, resolve=False)
        return self.stats.summary()

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
            self._worker = None


# --- realtime: a process and two shared-memory slots ---------------------------------------


def _worker_env() -> dict[str, str]:
    """The process's environment: one BLAS/OpenMP thread (two processes sharing two cores
    oversubscribe them otherwise)."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


class RealtimeGuidance:
    """The NMPC in its own process. The control loop posts and takes; it never waits. post()
    takes the controller's reference window, as SimtimeGuidance's does; the process makes the
    NMPC's reference states from it."""

    def __init__(self, cfg: GuidanceConfig, spec: NMPCSpec, params: VehicleParams,
                 window_rows: int | None = None) -> None:  # fmt: skip
        self.cfg = cfg
        self.spec = spec
        self.params = params
        self.n_aux = cfg.nmpc.horizon_steps
        self.dt_aux = cfg.nmpc.horizon_s / cfg.nmpc.horizon_steps
        self.stats = GuidanceStats("realtime", cfg.rate_hz, functions="in the guidance process")
        self._rows = np.zeros((window_rows or spec.horizon_steps + 1, WINDOW_COLS))
        self._req_buf = np.zeros(request_size(len(self._rows)))
        self._res_buf = np.zeros(result_size(self.n_aux))
        self.req: SharedSlot | None = None
        self.res: SharedSlot | None = None
        self._last_res_seq = 0
        self._last_failures = 0
        self._seen_beat = 0.0
        self._last_beat_wall = 0.0
        self._last_post_t: float | None = None
        self._plan: Plan | None = None
        self.process: Any = None
        self._stderr: Any = None
        self._start()

    def _start(self) -> None:
        """A new process with new slots and locks: a process killed while holding a lock would
        otherwise leave it taken for good."""
        self._close_slots()
        self.req = SharedSlot(len(self._req_buf))
        self.res = SharedSlot(len(self._res_buf))
        self._last_res_seq = 0
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - open for the process's lifetime
        # a fresh interpreter (not fork: the parent may hold Warp and threads; not
        # multiprocessing's spawn: it re-imports the caller's main module)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "controller.guidance_worker", self.spec.model_dump_json(), str(self.cfg.rate_hz),
             self.params.model_dump_json(), self.req.name, self.res.name, str(len(self._rows))],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._stderr, env=_worker_env(),
        )  # fmt: skip
        # a new process has startup_grace_s to beat for the first time
        self._last_beat_wall = time.time() + self.cfg.startup_grace_s - self.cfg.hang_timeout_s
        self._last_failures = 0

    def reset(self) -> None:
        self._plan = None
        self._last_post_t = None

    def _restart(self, t_s: float, kind: str, detail: str) -> None:
        self.stats.event(t_s, kind, detail)
        old_pid = self.process.pid
        if self.process.poll() is None:
            self.process.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):  # a killed process goes at once; never block long
            self.process.wait(timeout=0.1)
        self.stats.restarts += 1
        self._start()
        self.stats.event(t_s, "restart", f"pid {old_pid} replaced by {self.process.pid}")

    def _check_health(self, t_s: float) -> None:
        code = self.process.poll()
        if code is not None:
            self._restart(t_s, "crash", f"guidance process exited with code {code}{self._stderr_tail()}")
            return
        silent = time.time() - self._last_beat_wall
        if silent > self.cfg.hang_timeout_s:
            self._restart(t_s, "hang", f"no heartbeat for {silent:.2f} s")

    def due(self, t_s: float) -> bool:
        """Post at the process's rate: it solves only the latest request anyway."""
        return self._last_post_t is None or t_s - self._last_post_t >= 1.0 / self.cfg.rate_hz - 1e-9

    def post(self, t_s: float, state: Array, ref: RefWindow, sigma_hat: Array) -> None:
        pack_window(self._rows, ref, t_s, self.spec.horizon_s)  # a refused window changes nothing
        self._last_post_t = t_s
        b = self._req_buf
        b[0] = t_s
        pack_problem(b, REALTIME_HEAD, state, self._rows, sigma_hat)
        assert self.req is not None
        if not self.req.write(b, wait=False):  # the process holds the slot (or hangs in it): skip a step
            self.stats.event(t_s, "post_skipped", "request slot busy")

    def latest(self, t_s: float, steps: int, dt_s: float) -> Array | None:
        r = self._res_buf
        assert self.res is not None
        seq = self.res.try_read(r)
        if seq is not None and seq != self._last_res_seq:
            self._last_res_seq = seq
            if r[4] > self._seen_beat:
                self._seen_beat = float(r[4])
                self._last_beat_wall = time.time()
            failures = int(r[3])
            if failures > self._last_failures:
                self.stats.failures += failures - self._last_failures
                self.stats.event(t_s, "failed_solve", f"{failures - self._last_failures} in the process")
                self._last_failures = failures
            plan_t = float(r[0])
            if r[2] > 0.5 and (self._plan is None or plan_t > self._plan.t_s):
                self.stats.solves += 1
                self.stats.solve_ms.append(float(r[1]))
                self._plan = Plan(plan_t, r[5:].reshape(self.n_aux, NU).copy(), self.dt_aux)
        self._check_health(t_s)
        return _use(self._plan, t_s, steps, dt_s, self.cfg.max_age_s, self.stats)

    def _stderr_tail(self) -> str:
        return _stderr_tail(self._stderr)

    def summary(self) -> dict[str, Any]:
        return self.stats.summary()

    def ready(self) -> None:
        """Nothing to wait for: the control loop never waits on the realtime process."""

    def _close_slots(self) -> None:
        for slot in (self.req, self.res):
            if slot is not None:
                slot.close()
        self.req = self.res = None

    def close(self) -> None:
        if self.process is not None:
            if self.process.poll() is None:
                self.process.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=2.0)
        self._close_slots()


Guidance = SimtimeGuidance | RealtimeGuidance


def make_guidance(cfg: GuidanceConfig, cost: TrackingCost, rate: RateLoop, params: VehicleParams,
                  window_rows: int, constraints: Constraints | None = None) -> Guidance:  # fmt: skip
    """The guidance NMPC with the controller's own cost weights and rate-loop model, and the
    scenario's constraints' barrier; its posts take the controller's reference window of
    window_rows points."""
    spec = NMPCSpec.of(cfg.nmpc, cost, rate, constraints)
    kind = SimtimeGuidance if cfg.mode == "simtime" else RealtimeGuidance
    return kind(cfg, spec, params, window_rows)
