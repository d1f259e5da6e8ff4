"""The batch against the local executor with the noise disturbances (issue 27, item 4): the batch
draws its own per-vehicle device streams (harness.disturbances_batch), not numpy's, so a batched
vehicle and its single flight differ run by run; they must agree in distribution, and the streams
must be per vehicle and seed, never shared across the batch. (reports/batch/agreement.py is the
full-sized comparison: 100 seeds, and the paper's rotorpy cell.)

The distribution check, px4_pid, 20 seeds, 3 s flights, one batch of 20 against 20 single flights
(harness.runner.run_scenario, what a local executor's worker flies):
  - issue 27's criterion: each executor's mean MAE (and RMSE) inside the other's 95 % t interval;
  - Welch's t-test does not reject equal means at 5 %;
  - the spread over seeds agrees: the batch's standard deviation of the MAE within 1/2..2 times
    the local executor's (a stream shared across the batch would make it ~0 in the hover cell).
Not flaky: the seeds are fixed and both executors are deterministic on the CPU, so each run of
the test computes the same numbers; and they hold with margin (measured 2026-12-22, Warp CPU):
  circle_wind (wind + actuator and process noise; the error is the wind's, the noise moves the MAE
  by ~0.5 mm): MAE 154.51 mm batch vs 154.48 local, the difference 0.15 of the smaller 95 % half
  width (the criterion fails at 1), Welch p 0.84, SD ratio 1.17;
  a hover in strong actuator and process noise (the error is the noise's: a wrong noise scale moves
  the MAE in proportion): MAE 7.20 mm vs 6.99, 0.25 of the half width, p 0.73, SD ratio 0.94.
Seen failing (harness/disturbances_batch.py broken by hand, then restored): every vehicle on
vehicle 0's stream (all four tests), the stream keyed by the vehicle's row as well as its seed
(the two stream tests), the noise 1.5 times too strong (the hover cell: 10.80 mm against 6.99).
Statistical note: even for identical distributions, "each mean inside the other's 95 % interval"
fails for about 1 seed set in 6 (the difference of two means has sqrt(2) times one mean's
standard error); the margins above are what makes this seed set a stable test.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("warp")
pytest.importorskip("scipy")

from harness.batch import fly_batch
from harness.core import ExitStatus
from harness.metrics import compute_metrics
from harness.runner import run_scenario
from harness.scenario_io import LoadedScenario
from harness.suite.matrix import expand

pytestmark = pytest.mark.integration

SEEDS = 20


def _hover(tmp: Path) -> Path:
    path = tmp / "hover_noise.yaml"
    path.write_text(yaml.safe_dump({
        "name": "hover_noise", "duration_s": 3.0, "seed": 1, "vehicle": "table1",
        "trajectory": {"type": "hover", "altitude_m": 1.0},
        "disturbances": [{"type": "actuator_noise", "std_n": 0.3},
                         {"type": "process_noise", "force_std_n": 0.1, "torque_std_nm": 1.0e-3}],
        "controller": {"type": "px4_pid"},
    }))  # fmt: skip
    return path


def _interval(x: np.ndarray) -> tuple[float, float]:
    """(mean, half width of its 95 % t interval)."""
    from scipy import stats

    return float(x.mean()), float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def _agree(batch: np.ndarray, local: np.ndarray) -> tuple[bool, str]:
    from scipy import stats

    (mb, hb), (ml, hl) = _interval(batch), _interval(local)
    p = float(stats.ttest_ind(batch, local, equal_var=False).pvalue)
    sd_ratio = float(batch.std(ddof=1) / local.std(ddof=1))
    ok = abs(mb - ml) <= hl and abs(mb - ml) <= hb and p > 0.05 and 0.5 <= sd_ratio <= 2.0
    margin = abs(mb - ml) / min(hb, hl)
    what = (f"batch {mb * 1e3:.3f} +- {hb * 1e3:.3f} mm, local {ml * 1e3:.3f} +- {hl * 1e3:.3f} mm, "
            f"|diff| / half width {margin:.2f}, Welch p {p:.3f}, SD ratio {sd_ratio:.2f}")  # fmt: skip
    return ok, what


def _metrics(logs: list[Any]) -> dict[str, np.ndarray]:
    ms = [compute_metrics(lg) for lg in logs]
    assert all(lg.exit_status is ExitStatus.COMPLETED for lg in logs)
    return {"mae": np.array([m.mae_m for m in ms]), "rmse": np.array([m.rmse_m for m in ms])}


# circle_wind is left to reports/batch/agreement.md (100 seeds): its error is the wind's, the noise
# moves its MAE by ~0.5 mm, so in CI's 20 seeds it tells less than the hover cell (CI's time)
@pytest.mark.parametrize("cell", ["hover_noise"])
def test_batch_and_local_mae_distributions_agree(root: Path, tmp_path: Path, cell: str) -> None:
    path = root / "scenarios" / "circle_wind.yaml" if cell == "circle_wind" else _hover(tmp_path)
    loaded = [r.loaded for r in expand([path], seeds=SEEDS, duration_s=3.0)]
    assert len({ls.scenario.seed for ls in loaded}) == SEEDS
    assert {d.type for d in loaded[0].scenario.disturbances} >= {"actuator_noise", "process_noise"}  # type: ignore[attr-defined]
    batch = _metrics(fly_batch(loaded).logs)
    local = _metrics([run_scenario(ls) for ls in loaded])
    for name in ("mae", "rmse"):
        ok, what = _agree(batch[name], local[name])
        assert ok, f"{cell} {name}: {what}"


def _with_seed(ls: LoadedScenario, seed: int) -> LoadedScenario:
    return ls.model_copy(update={"scenario": ls.scenario.model_copy(update={"seed": seed})})


def test_streams_are_per_vehicle_and_seed(tmp_path: Path) -> None:
    """Vehicles of other seeds in one batch fly other noise (no stream shared); one seed flies the
    same flight, bit for bit, in a batch of 1 and anywhere in a batch of 5 (its stream is a
    function of its seed and the step, not of its row or the batch's size)."""
    (base,) = [r.loaded for r in expand([_hover(tmp_path)], seeds=1)]
    alone = fly_batch([_with_seed(base, 3)]).logs[0]
    logs = fly_batch([_with_seed(base, s) for s in (1, 3, 2, 3, 4)]).logs
    for lg in (logs[1], logs[3]):
        assert lg.exit_status is ExitStatus.COMPLETED
        np.testing.assert_array_equal(lg.state, alone.state)
        np.testing.assert_array_equal(lg.motor_thrusts_n, alone.motor_thrusts_n)
    others = [logs[0], logs[2], logs[4], alone]
    for i in range(len(others)):
        for j in range(i + 1, len(others)):  # 1 cm apart somewhere in 3 s of this noise
            assert np.abs(others[i].pos_w_m - others[j].pos_w_m).max() > 1e-3, (i, j)


def test_two_vehicles_noise_is_different_and_uncorrelated(tmp_path: Path) -> None:
    """The noise slots themselves: for two seeds in one batch, each of actuator_noise's and
    process_noise's effect columns differs at every step and is uncorrelated between the vehicles
    (|r| < 0.1 over 2,000 steps: independent streams give |r| ~ 0.02); the same seed twice gives the
    same stream."""
    import warp as wp

    from harness.core import hover_state
    from harness.core.batch import EFFECT_COLS
    from harness.disturbances import batch_disturbances
    from harness.plants import plant_params

    (base,) = [r.loaded for r in expand([_hover(tmp_path)], seeds=1)]
    cfgs = list(base.scenario.disturbances)
    params = plant_params(base.vehicle, base.scenario.plant.mismatch)  # type: ignore[attr-defined]
    seeds = [11, 12, 11]
    slots = batch_disturbances([cfgs] * 3, [params] * 3, seeds, "cpu")
    steps = 2000
    out = np.zeros((len(slots), steps, 3, EFFECT_COLS))
    with wp.ScopedDevice("cpu"):
        state = wp.array(np.tile(hover_state(np.array([0.0, 0.0, 1.0]), 0.0), (3, 1)).astype(np.float32), dtype=float)
        alive = wp.array(np.ones(3, dtype=np.int32), dtype=wp.int32)
        effect = wp.zeros((3, EFFECT_COLS), dtype=float)
        clock = wp.zeros(1, dtype=wp.int32)
        for k in range(steps):
            clock.assign(np.array([k], dtype=np.int32))
            for i, d in enumerate(slots):
                effect.zero_()
                d.add(clock, 1e-3, state, alive, effect)
                out[i, k] = effect.numpy()
    for i, cfg in enumerate(cfgs):
        cols = [c for c in range(EFFECT_COLS) if out[i, :, 0, c].std() > 0]
        assert cols, cfg.type  # type: ignore[attr-defined]
        np.testing.assert_array_equal(out[i, :, 0], out[i, :, 2])  # the same seed: the same stream
        for c in cols:
            a, b = out[i, :, 0, c], out[i, :, 1, c]
            assert np.all(a != b), (cfg.type, c)  # type: ignore[attr-defined]
            assert abs(np.corrcoef(a, b)[0, 1]) < 0.1, (cfg.type, c)  # type: ignore[attr-defined]
