"""The NMPC's CasADi functions compiled to C: the interpreted results bit for bit, a disk cache,
and the interpreted fallback where no compiler works."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

import casadi as cs

from controller.casadi_c import c_compiler, compile_c
from controller.nmpc import GaussNewtonNMPC, NMPCSpec
from harness.core import NU, NX, VehicleParams, hover_state

needs_cc = pytest.mark.skipif(c_compiler() is None, reason="no C compiler on this machine")


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("sampi_cache")


def _square() -> object:
    x = cs.SX.sym("x", 3)
    return cs.Function("square", [x], [x * x + cs.sin(x)])


@needs_cc
def test_compiled_nmpc_functions_are_the_interpreted_ones_bit_for_bit(
    params: VehicleParams, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(cache))
    compiled = GaussNewtonNMPC(NMPCSpec(), params)
    interpreted = GaussNewtonNMPC(NMPCSpec(compiled=False), params)
    assert compiled.functions == "c"
    assert interpreted.functions.startswith("interpreted")
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = hover_state(rng.normal(size=3), yaw_rad=float(rng.uniform(-3, 3)))
        x[3:6] = rng.normal(size=3)
        x[10:13] = rng.normal(size=3)
        u = np.column_stack([rng.uniform(0, 15, 20), rng.normal(size=(20, NU - 1))])
        sigma = 0.3 * rng.normal(size=6)
        for a, b in zip(compiled._lin(x, u.T, sigma), interpreted._lin(x, u.T, sigma), strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b))
        assert np.array_equal(np.asarray(compiled._roll(x, u.T, sigma)), np.asarray(interpreted._roll(x, u.T, sigma)))
    # and so a sequence of warm-started solves is the same
    ref = np.tile(hover_state(np.array([0.0, 0.0, 1.0])), (21, 1))
    x = hover_state(np.array([0.4, -0.3, 0.8]))
    for _ in range(10):
        sa = compiled.solve(x, ref, np.zeros(6), elapsed_s=0.02)
        sb = interpreted.solve(x, ref, np.zeros(6), elapsed_s=0.02)
        assert sa.ok and np.array_equal(sa.u, sb.u) and np.array_equal(sa.x, sb.x)
        x = sa.x[1]


@pytest.mark.parametrize("compiled", [True, False])
def test_the_buffered_calls_are_the_functions_own_bit_for_bit(
    params: VehicleParams, cache: Path, monkeypatch: pytest.MonkeyPatch, compiled: bool
) -> None:
    """The solver reads its functions' results from numpy buffers (no DM conversion): each is
    the function's own result, laid out as the solver used to take it from the DM."""
    if compiled and c_compiler() is None:
        pytest.skip("no C compiler on this machine")
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(cache))
    nmpc = GaussNewtonNMPC(NMPCSpec(compiled=compiled), params)
    n = nmpc.N
    rng = np.random.default_rng(8)
    for _ in range(20):
        x = hover_state(rng.normal(size=3), yaw_rad=float(rng.uniform(-3, 3)))
        x[3:6], x[10:13] = rng.normal(size=3), rng.normal(size=3)
        u = np.column_stack([rng.uniform(0, 15, n), rng.normal(size=(n, NU - 1))])
        sigma = 0.3 * rng.normal(size=6)
        xs, a_all, b_all = (np.asarray(v) for v in nmpc._lin(x, u.T, sigma))
        got_xs, got_a, got_b = nmpc._lin_buf(x, u, sigma)
        assert np.array_equal(got_xs, xs.T)
        assert np.array_equal(got_a.transpose(0, 2, 1), a_all.reshape(NX, n, NX).transpose(1, 0, 2))
        assert np.array_equal(got_b.transpose(0, 2, 1), b_all.reshape(NX, n, NU).transpose(1, 0, 2))
        assert np.count_nonzero(a_all == 0.0) > 0  # structural zeros among them: stored too
        (got_roll,) = nmpc._roll_buf(x, u, sigma)
        assert np.array_equal(got_roll, np.asarray(nmpc._roll(x, u.T, sigma)).T)


@needs_cc
def test_a_compiled_function_is_cached_by_its_source(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(cache))
    fn, how = compile_c(_square())
    assert how == "c" and fn is not None
    libs = sorted((cache / "casadi").glob("square_*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    again, _ = compile_c(_square())
    assert libs[0].stat().st_mtime_ns == stamp  # loaded, not built again
    v = np.array([0.3, -1.2, 2.0])
    assert np.array_equal(np.asarray(again(v)).ravel(), v * v + np.sin(v))
    x = cs.SX.sym("x", 3)
    compile_c(cs.Function("square", [x], [x * x]))  # another body under the same name
    assert len(list((cache / "casadi").glob("square_*.so"))) == 2


def test_without_a_compiler_the_nmpc_is_interpreted_and_says_why(
    params: VehicleParams, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert compile_c(_square()) == (None, "no C compiler (set CC, or install cc)")
    nmpc = GaussNewtonNMPC(NMPCSpec(), params)
    assert nmpc.functions == "interpreted (no C compiler (set CC, or install cc))"
    sol = nmpc.solve(hover_state(np.array([0.2, 0.0, 0.9])), np.tile(hover_state(np.zeros(3)), (21, 1)), np.zeros(6))
    assert sol.ok and sol.u.shape == (20, NU) and sol.x.shape == (21, NX)


def test_a_failing_compiler_falls_back_with_its_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path))
    bad = tmp_path / "badcc"
    bad.write_text("#!/bin/sh\necho 'badcc: cannot compile' >&2\nexit 3\n")
    bad.chmod(0o755)
    monkeypatch.setenv("CC", str(bad))
    fn, why = compile_c(_square())
    assert fn is None
    assert why == f"{bad} failed (3): badcc: cannot compile"
    assert not list((tmp_path / "casadi").glob("*.so"))  # nothing half-written left to load


@needs_cc
def test_a_cached_library_that_does_not_load_is_built_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path / "a"))
    assert compile_c(_square())[1] == "c"
    (built,) = (tmp_path / "a" / "casadi").glob("square_*.so")
    # the same key in another cache, where the file is not a library (truncated, another machine's);
    # never written over a loaded one: the builds rename a new file into place
    bogus = tmp_path / "b" / "casadi" / built.name
    bogus.parent.mkdir(parents=True)
    bogus.write_bytes(b"not a shared library")
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path / "b"))
    again, how = compile_c(_square())
    assert how == "c" and again is not None
    v = np.array([0.5, 1.5, -2.0])
    assert np.array_equal(np.asarray(again(v)).ravel(), v * v + np.sin(v))
    assert bogus.stat().st_size > 1000
