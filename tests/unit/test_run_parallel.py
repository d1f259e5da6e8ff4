"""run_parallel: the CPU engine's parallel sections (the rollout ranges' graph replays)."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("warp")

from controller.mppi_engine import run_parallel


def test_every_job_runs_once_and_two_threads_take_them() -> None:
    """Two jobs wait for each other (a barrier of two): they can only pass on two threads."""
    barrier = threading.Barrier(2, timeout=10.0)
    ran: list[tuple[int, int]] = []
    lock = threading.Lock()

    def job(i: int) -> None:
        if i < 2:
            barrier.wait()
        with lock:
            ran.append((i, threading.get_ident()))

    for _ in range(50):  # the section's lock handed back every time
        ran.clear()
        run_parallel([lambda i=i: job(i) for i in range(4)], threads=2)
        assert sorted(i for i, _ in ran) == [0, 1, 2, 3]
        assert len({ident for i, ident in ran if i < 2}) == 2


def test_a_failing_job_is_raised_after_the_others_have_run() -> None:
    done: list[int] = []

    def fail() -> None:
        raise ValueError("job 1 failed")

    jobs = [lambda: done.append(0), fail, lambda: done.append(2), lambda: done.append(3)]
    with pytest.raises(ValueError, match="job 1 failed"):
        run_parallel(jobs, threads=2)
    assert sorted(done) == [0, 2, 3]
    run_parallel([lambda: done.append(4)] * 2, threads=2)  # and the next section runs
    assert done.count(4) == 2
