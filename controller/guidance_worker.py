"""The realtime guidance process (`python -m controller.guidance_worker SPEC RATE PARAMS REQ RES`):
solve the latest posted request at its rate on the wall clock and publish the plan.

Wire format of the two slots (controller.shm.SharedSlot), float64:
request [t_s, x0 (nx), ref ((N+1) nx), sigma_hat (6)];
result  [t_solve_s, solve_ms, ok, failures, heartbeat wall time, u (N nu)].
"""

from __future__ import annotations

import sys
import time

import numpy as np

from controller.nmpc import NMPCSpec, make_nmpc
from controller.shm import SharedSlot
from harness.core import NU, NX, VehicleParams


def request_size(n_ref: int) -> int:
    return 1 + NX + n_ref * NX + 6  # t_s, x0, ref, sigma


def result_size(n_aux: int) -> int:
    return 5 + n_aux * NU  # t_solve_s, solve_ms, ok, failures, heartbeat wall time, u


def guidance_worker(spec_json: str, rate_hz: str, params_json: str, req_name: str, res_name: str) -> None:
    """The guidance process: solve the latest request at rate_hz on the wall clock, publish."""
    spec = NMPCSpec.model_validate_json(spec_json)
    params = VehicleParams.model_validate_json(params_json)
    nmpc = make_nmpc(spec, params)
    n_ref = spec.horizon_steps + 1
    req = SharedSlot(request_size(n_ref), req_name)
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
            x0 = buf[1 : 1 + NX]
            ref = buf[1 + NX : 1 + NX + n_ref * NX].reshape(n_ref, NX)
            sigma = buf[1 + NX + n_ref * NX :]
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
    guidance_worker(*sys.argv[1:6])
