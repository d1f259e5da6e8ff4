"""The guidance processes.

Realtime (`python -m controller.guidance_worker SPEC RATE PARAMS REQ RES W`): solve the latest
posted request at its rate on the wall clock and publish the plan. Wire format of the two slots
(controller.shm.SharedSlot), float64:
request [t_s, x0 (nx), window (W WINDOW_COLS), sigma_hat (6)];
result  [t_solve_s, solve_ms, ok, failures, heartbeat wall time, u (N nu)].

Simtime worker (`python -m controller.guidance_worker --lockstep SPEC PARAMS W`): solve every
request read from stdin, in order, and write each answer to stdout (the simtime guidance's solves,
beside the flight); whatever the solver libraries print goes to stderr instead. Frames, float64
little-endian:
request [command (0 solve, 1 reset: no answer), seq, t_s, elapsed_s (NaN: none), x0 (nx),
         window (W WINDOW_COLS), sigma_hat (6)];
answer  [ANSWER_MAGIC, seq, solve_ms, ok (1, 0; -1 in the hello, the first frame, seq 0), u (N nu)]
        + STATUS_BYTES of UTF-8 (the solve's status; the hello's: the NMPC's model functions).

The window is the controller's reference as it is (W points, controller.nmpc.pack_window's rows);
the worker makes the NMPC's reference states from it (controller.nmpc.window_states), so the
flight's process spends no time on them.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import IO, BinaryIO

import numpy as np

from controller.nmpc import WINDOW_COLS, NMPCSpec, make_nmpc, reference_grid_s, window_states
from controller.shm import SharedSlot
from harness.core import NU, NX, VehicleParams

REALTIME_HEAD = 1  # realtime request: t_s, then the problem
LOCKSTEP_HEAD = 4  # lockstep request: command, seq, t_s, elapsed_s, then the problem


def problem_size(n_win: int) -> int:
    """A request's problem: x0 (nx), the window (W WINDOW_COLS), sigma_hat (6)."""
    return NX + n_win * WINDOW_COLS + 6


def pack_problem(buf: np.ndarray, at: int, x0: np.ndarray, rows: np.ndarray, sigma: np.ndarray) -> None:
    """Write x0, the window's rows (W, WINDOW_COLS) and sigma_hat into buf from index at on."""
    end = at + NX + rows.size
    buf[at : at + NX] = x0
    buf[at + NX : end] = rows.ravel()
    buf[end:] = sigma


def unpack_problem(buf: np.ndarray, at: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x0 (nx,), window rows (W, WINDOW_COLS), sigma_hat (6,)): views into buf, from index at on."""
    n_win = (len(buf) - at - NX - 6) // WINDOW_COLS
    end = at + NX + n_win * WINDOW_COLS
    return buf[at : at + NX], buf[at + NX : end].reshape(n_win, WINDOW_COLS), buf[end:]


def request_size(n_win: int) -> int:
    return REALTIME_HEAD + problem_size(n_win)


def result_size(n_aux: int) -> int:
    return 5 + n_aux * NU  # t_solve_s, solve_ms, ok, failures, heartbeat wall time, u


STATUS_BYTES = 160
SOLVE, RESET = 0.0, 1.0
ANSWER_MAGIC = 1296651598.0  # b"NMPM": a frame read out of step is not taken for an answer


def lockstep_request_size(n_win: int) -> int:
    return LOCKSTEP_HEAD + problem_size(n_win)


def lockstep_answer_bytes(n_aux: int) -> int:
    return 8 * (4 + n_aux * NU) + STATUS_BYTES


def _answer(seq: float, solve_ms: float, ok: float, u: np.ndarray, status: str) -> bytes:
    head = np.concatenate([[ANSWER_MAGIC, seq, solve_ms, ok], u.ravel()]).astype("<f8").tobytes()
    return head + status.encode()[:STATUS_BYTES].ljust(STATUS_BYTES, b"\0")


def write_all(out: IO[bytes], data: bytes | memoryview) -> None:
    """All of data to out (a pipe may take part of a write)."""
    view = memoryview(data)
    while view:
        view = view[out.write(view) or 0 :]


def _read_exactly(stream: BinaryIO, buf: bytearray) -> bool:
    """Fill buf from stream; False at the end of the stream."""
    view, got = memoryview(buf), 0
    while got < len(buf):
        n = stream.readinto(view[got:])  # type: ignore[attr-defined]
        if not n:
            return False
        got += n
    return True


def lockstep_worker(spec_json: str, params_json: str, window_rows: str) -> None:
    """The simtime worker: every request, in order (the same solves as in the flight's process).
    Ctrl-C is the flight's to handle: the flight ends it by closing its input."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the answers get the stdout pipe to themselves: what C libraries print (IPOPT's banner) and
    # Python's print go to stderr
    answers = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    spec = NMPCSpec.model_validate_json(spec_json)
    params = VehicleParams.model_validate_json(params_json)
    nmpc = make_nmpc(spec, params)
    grid_s, n_aux = reference_grid_s(spec), spec.horizon_steps
    stdin = sys.stdin.buffer
    write_all(answers, _answer(0.0, 0.0, -1.0, np.zeros((n_aux, NU)), getattr(nmpc, "functions", "nlpsol")))
    raw = bytearray(8 * lockstep_request_size(int(window_rows)))
    req = np.frombuffer(raw, dtype="<f8")
    while _read_exactly(stdin, raw):  # the flight closes stdin when it ends
        if req[0] == RESET:
            nmpc.reset()
            continue
        elapsed = None if np.isnan(req[3]) else float(req[3])
        x0, rows, sigma = (a.copy() for a in unpack_problem(req, LOCKSTEP_HEAD))  # the buffer is read into next
        sol = nmpc.solve(x0, window_states(rows, grid_s, params.gravity_mps2), sigma, elapsed_s=elapsed)
        write_all(answers, _answer(float(req[1]), sol.solve_ms, float(sol.ok), sol.u, sol.status))


def guidance_worker(spec_json: str, rate_hz: str, params_json: str, req_name: str, res_name: str,
                    window_rows: str) -> None:  # fmt: skip
    """The guidance process: solve the latest request at rate_hz on the wall clock, publish."""
    spec = NMPCSpec.model_validate_json(spec_json)
    params = VehicleParams.model_validate_json(params_json)
    nmpc = make_nmpc(spec, params)
    grid_s = reference_grid_s(spec)
    req = SharedSlot(request_size(int(window_rows)), req_name)
    res = SharedSlot(result_size(spec.horizon_steps), res_name)
    buf = np.zeros(req.n)
    out = np.zeros(res.n)
    last_seq, failures, last_t = 0, 0, None
    period = 1.0 / float(rate_hz)
    next_t = time.monotonic()
    while True:
        seq = req.try_read(buf)
        if seq is not None and seq > 0 and seq != last_seq:
            last_seq = seq
            x0, rows, sigma = unpack_problem(buf, REALTIME_HEAD)
            ref = window_states(rows, grid_s, params.gravity_mps2)
            sol = nmpc.solve(x0, ref, sigma, elapsed_s=None if last_t is None else buf[0] - last_t)
            last_t = float(buf[0])
            if not sol.ok:
                failures += 1
            out[0], out[1], out[2], out[3] = buf[0], sol.solve_ms, float(sol.ok), failures
            if sol.ok:
                out[5:] = sol.u.ravel()
        out[4] = time.time()  # heartbeat
        res.write(out)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))


if __name__ == "__main__":
    if sys.argv[1] == "--lockstep":
        lockstep_worker(*sys.argv[2:5])
    else:
        guidance_worker(*sys.argv[1:7])
