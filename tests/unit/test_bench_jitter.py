"""`sampi bench jitter`: the paced loop measures how late its ticks start."""

from __future__ import annotations

from harness.bench import bench_jitter


def test_a_loop_that_keeps_up_is_on_time() -> None:
    j = bench_jitter(seconds=0.2, period_s=0.01, work_ms=0.5)
    assert j.ticks == 20 and j.period_ms == 10.0
    assert 0.0 <= j.median_ms <= j.p99_ms <= j.max_ms
    assert 0.0 <= j.max_at_s < 0.2


def test_work_longer_than_the_period_makes_every_tick_later() -> None:
    # 8 ms of work a 5 ms tick: tick k starts about 3 k ms behind its slot
    j = bench_jitter(seconds=0.1, period_s=0.005, work_ms=8.0)
    assert j.ticks == 20
    assert j.over_period >= 17  # every tick from the third on is more than a period late
    assert j.max_ms > 40.0 and abs(j.max_at_s - 0.095) < 1e-9  # the last tick is the latest
