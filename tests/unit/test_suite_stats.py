"""Pure parts of suites: table statistics and layout, results.jsonl, the gate's one-sided verdicts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from harness.suite import results
from harness.suite.compare import _judge
from harness.suite.gate import compare as gate_compare
from harness.suite.gate import judge_metric
from harness.suite.table import cells, layout, markdown, mean_std_ci, t975


def test_t_quantiles_match_scipy() -> None:
    stats = pytest.importorskip("scipy.stats")
    for df in (1, 2, 5, 10, 29, 30, 35, 50, 90, 200, 10_000):
        assert abs(t975(df) - stats.t.ppf(0.975, df)) < 2e-3, df


def test_mean_std_and_ci() -> None:
    s = mean_std_ci([1.0, 2.0, 3.0])
    assert s.n == 3 and s.mean == 2.0 and abs(s.std - 1.0) < 1e-12
    half = 4.303 / math.sqrt(3)
    assert abs(s.ci_low - (2 - half)) < 1e-9 and abs(s.ci_high - (2 + half)) < 1e-9
    one = mean_std_ci([0.5])
    assert one.mean == 0.5 and math.isnan(one.std) and math.isnan(one.ci_low)
    assert mean_std_ci([]).n == 0


def _rec(scn: str, ctrl: str, seed: int, mae: float | None, cond: str = "wind", crashed: bool = False,
         status: str = "ok") -> dict[str, object]:  # fmt: skip
    return {"run_id": f"{scn}-{ctrl}-{seed}", "scenario": scn, "controller": ctrl, "plant": "px4_like", "seed": seed,
            "sweep": {}, "condition": cond, "status": status, "crashed": crashed,
            "exit_status": "ground" if crashed else "completed" if status == "ok" else "error",
            "completed": status == "ok", "passed": status == "ok" and not crashed, "mae_m": mae,
            "rmse_m": None if mae is None else mae * 1.1}  # fmt: skip


def test_best_is_the_lowest_mean_without_a_crash() -> None:
    recs = [
        _rec("star_wind", "a", 1, 0.10), _rec("star_wind", "a", 2, 0.12),
        _rec("star_wind", "b", 1, 0.01), _rec("star_wind", "b", 2, 0.02, crashed=True),  # lower, but one crash
        _rec("star_wind", "c", 1, 0.08), _rec("star_wind", "c", 2, 0.09),
        _rec("star_nominal", "a", 1, 0.05, cond="nominal"),
        _rec("star_nominal", "c", 1, None, "nominal", status="error"),
    ]  # fmt: skip
    cs = {(c.column, c.controller): c for c in cells(recs)}
    assert cs[("star_wind", "c")].best and not cs[("star_wind", "b")].best and not cs[("star_wind", "a")].best
    assert cs[("star_wind", "b")].crashes == 1 and cs[("star_wind", "b")].mae.n == 1
    assert cs[("star_nominal", "a")].best and cs[("star_nominal", "c")].errors == 1
    assert list(layout(cells(recs))) == ["nominal", "wind"]  # the paper's order: Table II, then III
    md = markdown(recs)
    assert "**0.0850 ± 0.0071**" in md and "error 1/1" in md and "crash 1/2" in md


def test_results_survive_a_cut_line(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    results.append(path, {"run_id": "a", "exit_status": "completed", "mae_m": float("nan")})
    with path.open("a") as f:
        f.write('{"run_id": "b", "exit_st')  # a kill mid-write
    results.append(path, {"run_id": "c", "exit_status": "interrupted"})
    recs = results.read(path)
    assert [r["run_id"] for r in recs] == ["a", "c"] and recs[0]["mae_m"] is None
    assert results.finished(recs) == {"a"}  # an interrupted run is flown again on --resume
    assert all(json.loads(line) for line in path.read_text().splitlines()[::2])


def test_the_gate_is_one_sided() -> None:
    tol = {"abs": 0.002, "rel": 0.05}
    assert judge_metric("mae_m", 0.1, 0.104, tol)[0] == "pass"
    assert judge_metric("mae_m", 0.1, 0.106, tol)[0] == "REGRESSION"
    assert judge_metric("mae_m", 0.1, 0.01, tol)[0] == "improved"  # never a failure
    assert judge_metric("mae_m", 0.001, 0.0014, tol)[0] == "pass"  # the absolute floor, at most half the baseline
    assert judge_metric("mae_m", 0.001, 0.0029, tol)[0] == "REGRESSION"
    assert judge_metric("mae_m", 0.1, None, tol)[0] == "REGRESSION"  # the run raised
    assert judge_metric("crashed", False, True, {})[0] == "REGRESSION"
    assert judge_metric("crashed", True, False, {})[0] == "improved"
    assert judge_metric("whole_flight", True, False, {})[0] == "REGRESSION"
    base = {"runs": [{"id": "x", "metrics": {"mae_m": 0.1}, "tolerances": {"mae_m": {"abs": 0.0, "rel": 0.5}}}]}
    rows = gate_compare(base, [{"run_id": "x", "status": "ok", "mae_m": 0.14, "exit_status": "completed"}])
    assert next(r for r in rows if r.metric == "mae_m").verdict == "pass"  # the per-run tolerance applies


def test_compare_judges_growth_only() -> None:
    assert _judge(0.1, 0.2, 0.002, 0.05) == "WORSE"
    assert _judge(0.1, 0.05, 0.002, 0.05) == "better"
    assert _judge(0.1, 0.103, 0.002, 0.05) == "same"
    assert _judge(0.1, None, 0.002, 0.05) == "WORSE"


@pytest.mark.parametrize("base", [5e-4, 2.5e-4, 1e-5])
def test_an_8x_regression_of_a_sub_millimetre_metric_fails_the_gate(base: float) -> None:
    """The absolute floor (2 mm for MAE) is for floating-point noise: it cannot hide an 8x (or a
    2x) regression of a 0.5 mm, 0.25 mm or 0.01 mm metric, under the shipped tolerances."""
    shipped = json.loads((Path(__file__).resolve().parents[2] / "fixtures/baselines/ci.json").read_text())
    for metric, tol in shipped["tolerances"].items():
        assert judge_metric(metric, base, 8 * base, tol)[0] == "REGRESSION", metric
        assert judge_metric(metric, base, 2 * base, tol)[0] == "REGRESSION", metric
        assert judge_metric(metric, base, 1.01 * base, tol)[0] == "pass", metric
    rows = gate_compare(shipped, [{"run_id": "hover_px4_pid", "status": "ok", "mae_m": 8 * 0.000848,
                                   "exit_status": "completed"}])  # fmt: skip
    assert next(r for r in rows if r.run == "hover_px4_pid" and r.metric == "mae_m").regressed


def test_an_mae_interval_never_goes_below_zero() -> None:
    s = mean_std_ci([0.0002, 0.003], floor=0.0)
    assert s.ci_low == 0.0 and s.ci_high > s.mean  # unclipped it is negative
    assert mean_std_ci([0.0002, 0.003]).ci_low < 0.0
    recs = [_rec("hover", "a", 1, 0.0002, cond="nominal"), _rec("hover", "a", 2, 0.003, cond="nominal")]
    (cell,) = cells(recs)
    assert cell.mae.ci_low == 0.0
    md = markdown(recs)
    assert "[0.0000, " in md and "lower end clipped at 0" in md and "[-" not in md


def test_columns_are_named_as_the_paper_names_them() -> None:
    recs = [_rec(scn, "a", 1, 0.1) | {"trajectory": scn.split("_")[0]}
            for scn in ("circle_wind", "lemniscate_wind", "star_wind")]  # fmt: skip
    assert "| controller | Circle | Lemniscate | Star |" in markdown(recs)
    recs.append(_rec("circle_fan", "a", 1, 0.2) | {"trajectory": "circle"})  # two circles in one condition
    assert "| controller | Circle (circle_wind) | Lemniscate | Star | Circle (circle_fan) |" in markdown(recs)


def test_the_sweep_figure_pools_only_the_seeds_and_says_so(tmp_path: Path) -> None:
    from harness.suite.report import _Figures

    recs = [_rec("hover", "a", seed, 0.01 * seed + gain + 10 * other) | {"sweep": {"gain": gain, "other": other}}
            for seed in (1, 2, 3) for gain in (1, 2) for other in (0, 1)]  # fmt: skip
    for r in recs:
        r["run_dir"] = "x"
    figs: list[object] = []

    class Keep(_Figures):
        def save(self, fig: object, name: str, caption: str) -> None:
            figs.append(fig)
            self.made.append((name, caption))

    f = Keep(tmp_path, recs)
    f.sweeps()
    (name, caption), *_ = f.made
    assert name == "mae_vs_gain.png" and "mean ± std over 3 seeds" in caption and "other swept keys" in caption
    ax = figs[0].axes[0]  # type: ignore[attr-defined]
    assert len(ax.containers) == 2  # one line per value of `other`, none pooled across it
    assert "over 3 seeds" in figs[0]._suptitle.get_text() and ax.get_title() == "hover"  # type: ignore[attr-defined]
    for bars in ax.containers:
        assert np.ptp(bars.lines[0].get_ydata()) == pytest.approx(1.0)  # gain 1 -> 2 within one value of other


def _monte_carlo_suite(tmp_path: Path) -> list[dict[str, object]]:
    """A hand-made results.jsonl: sa_mppi's 21 completed flights (MAE 0.001 .. 0.021 m, shuffled)
    and one crash (its MAE of 5 m must be in no quantile), one run that raised (not flown); mppi's
    4 flights, all crashed."""
    recs = [_rec("circle_wind", "sa_mppi", seed, 0.001 * (1 + (5 * seed) % 21)) for seed in range(21)]
    recs += [_rec("circle_wind", "sa_mppi", 21, 5.0, crashed=True), _rec("circle_wind", "sa_mppi", 22, None,
             status="error")]  # fmt: skip
    recs += [_rec("circle_wind", "mppi", seed, 3.0, crashed=True) for seed in range(4)]
    for r in recs:
        r["trajectory"] = "circle"
        results.append(tmp_path / "results.jsonl", r)
    return results.read(tmp_path / "results.jsonl")


def test_crash_rate_and_mae_quantiles_per_cell(tmp_path: Path) -> None:
    import csv

    from harness.suite.table import write_tables

    recs = _monte_carlo_suite(tmp_path)
    cs = {c.controller: c for c in cells(recs)}
    sa, mppi = cs["sa_mppi"], cs["mppi"]
    assert (sa.flown, sa.crashes, sa.mae.n, mppi.flown, mppi.crashes, mppi.mae.n) == (22, 1, 21, 4, 4, 0)
    assert sa.mae_quantiles == pytest.approx({"p5": 0.002, "median": 0.011, "p95": 0.020})
    assert mppi.mae_quantiles == {"p5": None, "median": None, "p95": None}
    write_tables(tmp_path, recs)
    md = (tmp_path / "table.md").read_text()
    assert "seeds 0-22." in md and "## wind: crash rate and MAE quantiles" in md
    # 1 of 22: Wilson [0.00807, 0.21798] (by hand: centre 0.113029 -+ 0.104956), 0.8-21.8 % rounded outward;
    # 4 of 4: [0.5101, 1]
    assert "| Circle | sa_mppi | 1 / 22 | 0.8-21.8 % | 0.0020 | 0.0110 | 0.0200 | 21 |" in md
    assert "| Circle | mppi | 4 / 4 | 51.0-100 % | - | - | - | 0 |" in md
    assert max(len(line) for line in md.splitlines() if line.startswith("| Circle |")) <= 80  # 80 columns
    with (tmp_path / "table.csv").open() as f:
        row = next(r for r in csv.DictReader(f) if r["controller"] == "sa_mppi")
    assert row["flown"] == "22" and float(row["crash_rate"]) == pytest.approx(1 / 22)
    assert float(row["crash_rate_ci95_low"]) == pytest.approx(0.00807, abs=5e-6)
    assert float(row["crash_rate_ci95_high"]) == pytest.approx(0.21798, abs=5e-6)
    assert float(row["mae_p5_m"]) == pytest.approx(0.002) and float(row["mae_p95_m"]) == pytest.approx(0.020)


def test_a_crash_free_cell_states_its_upper_bound() -> None:
    from harness.core.stats import wilson_interval
    from harness.suite.table import percent_interval, seed_ranges

    assert percent_interval(*wilson_interval(0, 1000)) == "0-0.383 %"  # 0.38268 %: rounded up, never down
    assert percent_interval(*wilson_interval(1000, 1000)) == "99.617-100 %"
    assert percent_interval(*wilson_interval(5, 10)) == "23.6-76.4 %"  # 23.66-76.34, outward
    assert percent_interval(math.nan, math.nan) == "-"
    assert seed_ranges([3, 1, 2, 7, 10, 9, 2]) == "1-3, 7, 9-10"


def test_the_report_draws_the_mae_distribution_per_controller(tmp_path: Path) -> None:
    from harness.suite.report import _Figures, write_report

    recs = _monte_carlo_suite(tmp_path)
    write_report(tmp_path, recs)
    assert (tmp_path / "figures" / "mae_distribution.png").stat().st_size > 0
    md = (tmp_path / "report.md").read_text()
    assert "(figures/mae_distribution.png)" in md and "| Circle | sa_mppi | 1 / 22 |" in md
    assert '<img src="figures/mae_distribution.png"' in (tmp_path / "report.html").read_text()

    figs: list[object] = []

    class Keep(_Figures):
        def save(self, fig: object, name: str, caption: str) -> None:
            figs.append(fig)

    Keep(tmp_path, recs).mae_distribution()
    (ax,) = [a for a in figs[0].axes if a.get_visible()]  # type: ignore[attr-defined]
    ys = sorted({round(float(y), 9) for line in ax.lines for y in line.get_ydata()})
    # one box (mppi completed none): whiskers at p5 and p95, the median, the two flights beyond as dots
    assert {0.001, 0.002, 0.011, 0.020, 0.021} <= set(ys) and max(ys) < 1.0  # the crash's 5 m is not in it
    assert [t.get_text() for t in ax.get_xticklabels()] == ["sa_mppi\nn=21, 1 crashed, 1 other", "mppi\nn=0, 4 crashed"]
    assert ax.get_title() == "wind: Circle" and ax.get_yscale() == "log"  # 0.001 .. 0.021: a spread of 21x

    none = [r | {"status": "error", "mae_m": None, "completed": False} for r in recs]
    f = Keep(tmp_path, none)
    f.mae_distribution()
    assert f.skipped == ["MAE distribution: no run flew the whole scenario"]


def test_seeds_that_share_randomness_are_said_to() -> None:
    """A cell's MAEs in seed order: a slow drift over the seeds (neighbours alike, as when seed
    s + 1 drew seed s's sampling noise a step later) is flagged under its condition's table; the
    same values shuffled, or fewer than 20 flights, are not."""
    from harness.suite.table import markdown

    rng = np.random.default_rng(3)
    drift = 0.05 + 0.002 * np.sin(np.arange(200) / 15.0) + rng.normal(0, 2e-4, 200)
    shuffled = rng.permutation(drift)
    recs = [_rec("circle_nominal", "a", s, float(v), cond="nominal") for s, v in enumerate(drift)]
    recs += [_rec("circle_nominal", "b", s, float(v), cond="nominal") for s, v in enumerate(shuffled)]
    recs += [_rec("circle_nominal", "c", s, float(v), cond="nominal") for s, v in enumerate(drift[:19])]
    recs.reverse()  # the records' order is not the seeds'
    cs = {c.controller: c for c in cells(recs)}
    assert cs["a"].seed_corr > 0.9 and cs["a"].seeds_dependent
    assert abs(cs["b"].seed_corr) < 4 / np.sqrt(200) and not cs["b"].seeds_dependent
    assert math.isnan(cs["c"].seed_corr) and not cs["c"].seeds_dependent
    line = next(x for x in markdown(recs).splitlines() if x.startswith("**Seeds not independent**"))
    assert "circle_nominal a: +0.9" in line and "over 200" in line and " b:" not in line and " c:" not in line
