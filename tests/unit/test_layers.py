"""Imports run one way: cli -> harness orchestration -> parts (controller/, plants, disturbances,
trajectories) -> harness.core. Every import counts: top-level, lazy (inside functions) and
TYPE_CHECKING ones; `from pkg import x` counts pkg/__init__ as well as pkg.x."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("harness", "controller")
PARTS = ("controller", "harness.plants", "harness.disturbances", "harness.trajectories", "harness.rig")


def _modules() -> dict[str, Path]:
    mods = {"cli": ROOT / "cli.py"}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            mods[".".join(parts)] = path
    return mods


def _imports(path: Path, mods: dict[str, Path]) -> Iterator[str]:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from pkg import x` reads x off pkg, so pkg/__init__ runs first (and everything it
            # imports), even when x is a submodule: an edge to pkg as well as to pkg.x.
            yield node.module
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if full in mods:
                    yield full


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        graph[name] = {m for m in _imports(path, mods) if m in mods and m != name}
    return graph


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle found by a depth-first search (one representative per back edge)."""
    found: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                found.append([*stack[stack.index(m) :], m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    return found


def test_the_graph_sees_lazy_imports() -> None:
    """The walker finds an import inside a function (cli imports the harness lazily)."""
    assert "harness.runner" in import_graph()["cli"]


def test_there_is_no_import_cycle() -> None:
    assert _cycles(import_graph()) == []


def test_the_core_imports_nothing_else_of_the_project() -> None:
    graph = import_graph()
    bad = {(a, b) for a, deps in graph.items() if _within(a, "harness.core") for b in deps}
    bad = {(a, b) for a, b in bad if not _within(b, "harness.core")}
    assert bad == set()


def _part(module: str) -> str | None:
    """The part a module belongs to: a part's package or module, or its batched companion
    `<part>_batch` (harness.disturbances_batch: the Warp kernels beside a one-module part)."""
    return next((p for p in PARTS if _within(module, p) or _within(module, p + "_batch")), None)


def test_parts_take_from_the_harness_only_the_core() -> None:
    graph = import_graph()
    breaches = set()
    for a, deps in graph.items():
        own = _part(a)
        if own is None:
            continue
        for b in deps:
            if _within(b, "harness.core") or _part(b) == own:
                continue
            breaches.add((a, b))
    assert breaches == set()


def test_a_companion_is_its_parts_own_and_no_other() -> None:
    assert _part("harness.disturbances_batch") == _part("harness.disturbances") == "harness.disturbances"
    assert _part("harness.disturbances_batches") is None and _part("harness.flight") is None


def test_nothing_imports_the_cli() -> None:
    graph = import_graph()
    assert [a for a, deps in graph.items() if "cli" in deps] == []


def test_the_core_knows_no_repository_paths() -> None:
    for path in (ROOT / "harness" / "core").rglob("*.py"):
        text = path.read_text()
        assert "fixtures" not in text and "__file__" not in text, path


def test_a_breach_would_be_found(tmp_path: Path) -> None:
    """The cycle finder is not vacuous: a two-module cycle is reported."""
    assert _cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b", "a"]]


def test_from_a_package_import_counts_the_package_init(tmp_path: Path) -> None:
    """`from pkg import sub` inside pkg runs pkg/__init__ first: the walker draws an edge to pkg as
    well as to pkg.sub, so a cycle through a package's __init__ (pkg/__init__ -> pkg.run -> pkg)
    is found."""
    run = tmp_path / "run.py"
    run.write_text("from pkg import checks as ck\nimport pkg.limits\n")
    mods = {"pkg": tmp_path / "__init__.py", "pkg.checks": tmp_path / "c.py", "pkg.limits": tmp_path / "l.py",
            "pkg.run": run}
    assert set(_imports(run, mods)) == {"pkg", "pkg.checks", "pkg.limits"}
    assert _cycles({"pkg": {"pkg.run"}, "pkg.run": {"pkg", "pkg.checks"}, "pkg.checks": set()}) == [
        ["pkg", "pkg.run", "pkg"]
    ]
