"""The suite's matrix: expansion order and count, and every bad input named (nothing runs here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.suite.matrix import (
    SuiteInputError,
    condition_of,
    expand,
    key_path,
    parse_names,
    parse_seed_list,
    parse_sweeps,
    split_top,
)


@pytest.fixture()
def paper(root: Path) -> Path:
    return root / "scenarios" / "paper"


def test_the_matrix_is_the_product_in_order(paper: Path) -> None:
    files = [paper / "circle_wind.yaml", paper / "star_composite.yaml"]
    runs = expand(files, controllers=["px4_pid", "sa_mppi"], seeds=2, sweeps=[("duration_s", [1.0, 2.0])])
    assert len(runs) == 2 * 2 * 2 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    first = runs[0]
    assert (first.scenario, first.controller, first.seed) == ("circle_wind", "px4_pid", 102)
    assert first.sweep == {"duration_s": 1.0}
    assert [r.seed for r in runs[:4]] == [102, 103, 102, 103]  # seeds innermost, from the file's seed
    assert all(r.loaded.scenario.seed == r.seed for r in runs)
    assert all(r.loaded.scenario.duration_s == r.sweep["duration_s"] for r in runs)
    assert {r.loaded.scenario.controller.type for r in runs} == {"px4_pid", "sa_mppi"}


def test_seed_list_and_sweep_values_reach_the_scenario(paper: Path) -> None:
    sweeps = parse_sweeps(["controller.gamma=0,0.05", "disturbances[0].mean_wind_w_mps=[1,0,0],[5,0,0]"])
    runs = expand([paper / "star_composite.yaml"], seed_list=[3, 9], sweeps=sweeps)
    assert len(runs) == 2 * 2 * 2
    got = {(r.seed, r.loaded.scenario.controller.gamma, r.loaded.scenario.disturbances[0].mean_wind_w_mps)
           for r in runs}  # fmt: skip
    assert (9, 0.05, (5.0, 0.0, 0.0)) in got and (3, 0.0, (1.0, 0.0, 0.0)) in got
    assert runs[0].meta()["sweep"] == {"controller.gamma": 0, "disturbances[0].mean_wind_w_mps": [1, 0, 0]}


def test_a_sweep_key_that_is_not_a_field_is_named(paper: Path) -> None:
    for key in ("controller.gama=1", "disturbances[9].vel_w_mps=[1,0,0]", "nothing=1"):
        with pytest.raises(SuiteInputError, match=r"--sweep " + key.split("=")[0].replace("[", r"\[")):
            expand([paper / "star_composite.yaml"], sweeps=parse_sweeps([key]))
    with pytest.raises(SuiteInputError, match="not a field of scenario star_composite"):  # px4_pid has no gamma
        expand([paper / "star_composite.yaml"], controllers=["px4_pid"], sweeps=parse_sweeps(["controller.gamma=0"]))
    with pytest.raises(SuiteInputError, match=r"--sweep controller.gamma=-1"):  # a field, but a refused value
        expand([paper / "star_composite.yaml"], sweeps=parse_sweeps(["controller.gamma=-1"]))
    with pytest.raises(SuiteInputError, match="--sweep"):
        parse_sweeps(["controller.gamma"])


def test_bad_lists_are_named() -> None:
    with pytest.raises(SuiteInputError, match=r"--seed-list: 'x' is not an integer"):
        parse_seed_list("1,x")
    with pytest.raises(SuiteInputError, match=r"--seed-list: '2.5' is not an integer"):
        parse_seed_list("2.5")
    with pytest.raises(SuiteInputError, match="--seed-list: seeds must be >= 0"):
        parse_seed_list("-1")
    with pytest.raises(SuiteInputError, match="--controllers: unknown nope"):
        parse_names("--controllers", "px4_pid,nope", ("px4_pid", "mppi"))
    with pytest.raises(SuiteInputError, match="--plants: empty list"):
        parse_names("--plants", ",", ("px4_like",))
    assert parse_names("--controllers", None, ("px4_pid",)) is None


def test_empty_matrix_and_duplicates_are_refused(paper: Path, tmp_path: Path) -> None:
    with pytest.raises(SuiteInputError, match="PATH: no scenario files"):
        expand([])
    with pytest.raises(SuiteInputError, match=r"a folder with no \.yaml"):
        expand([tmp_path])
    with pytest.raises(SuiteInputError, match="appears twice"):
        expand([paper / "star_wind.yaml", paper / "star_wind.yaml"])
    with pytest.raises(SuiteInputError, match="--seeds and --seed-list"):
        expand([paper / "star_wind.yaml"], seeds=2, seed_list=[1])


def test_a_folder_stands_for_its_scenarios(paper: Path) -> None:
    runs = expand([paper])
    assert len(runs) == 9
    assert {condition_of(r.loaded.scenario) for r in runs} == {"nominal", "wind", "composite"}
    assert {r.loaded.scenario.trajectory.type for r in runs} == {"circle", "lemniscate", "sharp_star"}


def test_parsing_helpers() -> None:
    assert split_top("a,[1,2],b") == ["a", "[1,2]", "b"]
    assert key_path("disturbances[0].vel_w_mps") == ["disturbances", 0, "vel_w_mps"]
    with pytest.raises(SuiteInputError):
        key_path("controller..gamma")
