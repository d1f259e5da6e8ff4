"""sampi: fly scenario files against a simulated PX4-like quadrotor and judge them.

A thin typer layer over the harness: parse, call, print, exit with the verdict.
Exit codes: 0 every gate passed, 1 a gate failed or the flight did not complete, 2 invalid input
(nothing flown, nothing written), 130 Ctrl-C, 143 SIGTERM (both write what was flown).
"""

from __future__ import annotations

import datetime as _dt
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Hardware-in-the-loop test harness and flight-ops CLI for agile quadrotor flight (SA-MPPI).",
)
# Piped into a CI log: no colour codes, no 80-column wrapping (rich wraps at 80 when it cannot
# ask the terminal), and tables as plain text lines.
console = Console(stderr=True, width=None if sys.stderr.isatty() else 200)
out = Console(width=None if sys.stdout.isatty() else 200)


def _version(value: bool) -> None:
    if value:
        from harness import __version__
        from harness.provenance import git_commit

        commit = git_commit()
        out.print(f"sampi {__version__}" + (f" ({commit})" if commit else ""), highlight=False)
        raise typer.Exit(0)


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    """Hardware-in-the-loop test harness and flight-ops CLI for agile quadrotor flight (SA-MPPI)."""


def print_table(title: str, columns: tuple[str, ...] | list[str], rows: list[list[str]]) -> None:
    """A rich table on a terminal; tab-free plain text lines (title, header, rows) otherwise."""
    if out.is_terminal:
        table = Table(title=title, show_header=True)
        for col in columns:
            table.add_column(col)
        for row in rows:
            table.add_row(*row)
        out.print(table)
        return
    widths = [max([len(str(c))] + [len(_plain(r[i])) for r in rows]) for i, c in enumerate(columns)]
    out.print(title, highlight=False, markup=False)
    out.print("  ".join(str(c).ljust(w) for c, w in zip(columns, widths, strict=True)), highlight=False, markup=False)
    for r in rows:
        out.print("  ".join(_plain(v).ljust(w) for v, w in zip(r, widths, strict=True)), highlight=False, markup=False)


def _plain(text: str) -> str:
    """Text without rich markup tags such as [green]...[/]."""
    from rich.text import Text

    return Text.from_markup(str(text)).plain

EXIT_PASS, EXIT_FAIL, EXIT_INVALID, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


def _fail_input(messages: list[str]) -> None:
    for m in messages:
        console.print(f"[red]error:[/] {m}", highlight=False, soft_wrap=True)
    raise typer.Exit(EXIT_INVALID)


def _check_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse an output folder that cannot be written, before anything is built or flown (exit 2).
    Nothing is created here."""
    import os
    import tempfile

    if out_dir.exists() and not out_dir.is_dir():
        _fail_input([f"--out {out_dir}: exists and is not a folder"])
    for parent in out_dir.parents:
        if parent.exists() and not parent.is_dir():
            _fail_input([f"--out {out_dir}: {parent} is a file, not a folder"])
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        _fail_input([f"--out {out_dir}: the folder is not empty; pass --force to overwrite it or choose another"])
    existing = next(p for p in (out_dir, *out_dir.parents) if p.exists())
    try:  # a real write, since permission bits say nothing for root or a read-only mount
        fd, probe = tempfile.mkstemp(prefix=".sampi-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        _fail_input([f"--out {out_dir}: cannot write in {existing}: {e.strerror or e}"])


with warnings.catch_warnings():  # click's optional-value option; typer marks the pass-through deprecated
    warnings.simplefilter("ignore", DeprecationWarning)
    VIEW_OPTION = typer.Option(
        "--view", is_flag=False, flag_value="spawn", metavar="[URL]",
        help="stream the flight to a rerun viewer as it flies: spawn one, or connect to URL",
    )  # fmt: skip


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML file")],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="output folder (default reports/runs/<scenario>-<time>)")
    ] = None,
    controller: Annotated[str | None, typer.Option(help="override the scenario's controller type")] = None,
    seed: Annotated[int | None, typer.Option(help="override the scenario's seed")] = None,
    duration: Annotated[float | None, typer.Option(help="override duration_s")] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda:0 (for the Warp controllers)")] = "cpu",
    force: Annotated[bool, typer.Option("--force", help="overwrite a non-empty --out folder")] = False,
    view: Annotated[str | None, VIEW_OPTION] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Fly SCENARIO in simulated time, write the logs and report, exit with the verdict."""
    from harness.scenario_io import ScenarioError, apply_overrides, load_scenario

    if not (device == "cpu" or device.startswith("cuda")):
        _fail_input([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    try:
        loaded, overrides = apply_overrides(
            load_scenario(scenario), controller=controller, seed=seed, duration_s=duration
        )
    except ScenarioError as e:
        _fail_input(e.messages)
    scn = loaded.scenario
    for o in overrides:
        if o.get("dropped"):
            console.print(
                f"[yellow]note:[/] --controller {o['now']['type']} replaces the scenario's {o['was']['type']} "
                f"and drops its fields: {', '.join(o['dropped'])}",
                highlight=False, soft_wrap=True,
            )  # fmt: skip

    from harness.flight import FlightBuildError, build
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.provenance import provenance
    from harness.record import summary_dict, write_all
    from harness.runner import fly

    if out_dir is None:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = Path("reports/runs") / f"{scn.name}-{stamp}"
    _check_out_dir(out_dir, force)
    try:
        flight = build(loaded, device=device)
    except FlightBuildError as e:
        _fail_input([f"{scenario}: {e}"])
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        flight.controller.close()
        _fail_input([f"--out {out_dir}: cannot create it: {e.strerror or e}"])

    progress = Progress(
        TextColumn(f"[bold]{scn.name}[/] {scn.controller.type}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} s sim"),
        TimeRemainingColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
    )
    live = None
    if view is not None:
        from harness.record.live import LiveView, LiveViewError
        from harness.trajectories import ref_window

        ref_path = ref_window(flight.trajectory, 0.0, max(1, round(scn.duration_s * 20)), 0.05).pos_w_m
        try:
            live = LiveView(view, f"{scn.name}-{scn.controller.type}-{scn.seed}", ref_path)
        except LiveViewError as e:
            flight.controller.close()
            _fail_input([str(e)])

    def tick(t: float, x: Any, ref: Any) -> None:
        if live is not None:
            live.tick(t, x, ref, float(((x[0] - ref[0]) ** 2 + (x[1] - ref[1]) ** 2 + (x[2] - ref[2]) ** 2) ** 0.5))

    from harness.disturbances import active_windows

    with progress:
        task = progress.add_task("fly", total=scn.duration_s)
        log = fly(flight, on_progress=lambda t: progress.update(task, completed=t), on_tick=tick if live else None)
    metrics = compute_metrics(log)
    verdict = judge(metrics, scn.gates)
    extra = {
        "scenario_file": str(scenario),
        "device": device,
        "disturbance_windows": active_windows(list(scn.disturbances), scn.duration_s),
        "provenance": provenance(sys.argv, overrides),
    }
    summary = summary_dict(log, metrics, verdict, scn.duration_s, extra=extra)
    problems = write_all(out_dir, log, summary)
    if live is not None:
        try:
            live.finish(summary, log.t_s)
        except Exception as e:
            problems.append(f"live view: {type(e).__name__}: {e}")
    for p in problems:
        console.print(f"[yellow]warning:[/] could not write {p}", highlight=False, soft_wrap=True)

    rows = []
    for g in verdict.gates:
        value = f"{g.value:.4f}" if isinstance(g.value, float) else str(g.value)
        result = ("[green]pass[/]" if g.passed else "[red]FAIL[/]") + (f" ({g.note})" if g.note else "")
        rows.append([g.name, value, str(g.limit), result])
    print_table(f"{scn.name}: {verdict.word}", ("gate", "value", "limit", "result"), rows)
    out.print(
        f"{summary['exit_message']}; MAE {metrics.mae_m:.4f} m, RMSE {metrics.rmse_m:.4f} m, "
        f"step median {metrics.step_ms['median']:.3f} ms",
        highlight=False,
    )
    out.print(f"verdict: {verdict.word}", highlight=False)
    out.print(f"wrote {out_dir}/", highlight=False)
    if log.error:
        console.print(f"[red]controller error:[/] {log.error}", highlight=False)
    raise typer.Exit(verdict.exit_code)


@app.command()
def validate(scenarios: Annotated[list[Path], typer.Argument(help="scenario YAML files")]) -> None:
    """Check scenario files without running them (exit 2 if any is invalid)."""
    from harness.scenario_io import ScenarioError, load_scenario

    bad = False
    for path in scenarios:
        try:
            loaded = load_scenario(path)
        except ScenarioError as e:
            bad = True
            for m in e.messages:
                console.print(f"[red]error:[/] {m}", highlight=False, soft_wrap=True)
            continue
        s = loaded.scenario
        out.print(f"ok  {path}: {s.name}, {s.trajectory.type}, {s.controller.type}, {s.duration_s} s", highlight=False)
    raise typer.Exit(EXIT_INVALID if bad else EXIT_PASS)


bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks: timings are measured here, never in tests.")
app.add_typer(bench_app, name="bench")


@bench_app.command("controllers")
def bench_controllers(
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    controller: Annotated[list[str] | None, typer.Option(help="controller types (default: all)")] = None,
    steps: Annotated[int, typer.Option(min=10, help="timed steps per controller")] = 300,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
    check: Annotated[
        Path | None, typer.Option(help="compare sa_mppi engine steps with a trace from `sampi bench trace`")
    ] = None,
) -> None:
    """Time each controller's step after a warm-up: median, p99 and max in ms, with K, L, N and
    memory."""
    import json
    import os

    from controller.registry import CONTROLLERS
    from harness import bench

    if not (device == "cpu" or device.startswith("cuda")):
        _fail_input([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    names = tuple(controller) if controller else bench.DEFAULT_CONTROLLERS
    if controller is None:
        import importlib.util

        if importlib.util.find_spec("casadi") is None:  # l1_mpc needs CasADi (the nmpc extra)
            names = tuple(n for n in names if n != "l1_mpc")
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        _fail_input([f"--controller: unknown {', '.join(unknown)} (known: {', '.join(CONTROLLERS)})"])
    rows = bench.bench_controllers(device=device, names=names, steps=steps)
    table = Table(title=f"controller step, {device}, {os.cpu_count()} CPUs, {bench.machine()}")
    cols = ("controller", "device", "K", "L", "N", "median ms", "p99 ms", "max ms", "engine median", "engine p99",
            "buffers MiB", "RSS MiB")  # fmt: skip
    for col in cols:
        table.add_column(col)
    for r in rows:
        table.add_row(
            r.controller, r.device, str(r.K or "-"), str(r.L or "-"), str(r.N or "-"),
            f"{r.median_ms:.3f}", f"{r.p99_ms:.3f}", f"{r.max_ms:.3f}",
            "-" if r.engine_median_ms is None else f"{r.engine_median_ms:.3f}",
            "-" if r.engine_p99_ms is None else f"{r.engine_p99_ms:.3f}",
            "-" if r.buffers_mib is None else f"{r.buffers_mib:.2f}", f"{r.peak_rss_mib:.0f}",
        )  # fmt: skip
    out.print(table)
    result: dict[str, object] = {
        "command": f"sampi bench controllers --device {device} --steps {steps}",
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "machine": bench.machine(),
        "cpus": os.cpu_count(),
        "results": bench.as_dicts(rows),
    }
    if check is not None:
        import numpy as np

        ref = dict(np.load(check))
        diff = bench.compare_traces(ref, bench.engine_trace(device, steps=len(ref["out"])))
        out.print(f"sa_mppi engine on {device} vs the trace {check}: {diff}", highlight=False)
        result["trace_comparison"] = {"trace": str(check), **diff}
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(result, indent=2) + "\n")


@bench_app.command("profile")
def bench_profile(
    controller: Annotated[str, typer.Option(help="an MPPI-family controller")] = "sa_mppi",
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    repeats: Annotated[int, typer.Option(min=10)] = 200,
) -> None:
    """Median ms of the parts of one control step (where the time goes)."""
    from harness import bench

    if controller not in ("mppi", "l1_mppi", "sa_mppi"):
        _fail_input([f"--controller: {controller!r} has no Warp engine (mppi, l1_mppi, sa_mppi)"])
    res = bench.profile_step(controller, device, repeats)
    steps = res.pop("rollout_steps")
    for key, ms in res.items():
        out.print(f"{key:24s} {ms:8.3f} ms", highlight=False)
    out.print(
        f"rollout kernel per model step: {res['rollout_kernel'] / steps * 1e6:.1f} ns ({steps:.0f} steps)",
        highlight=False,
    )


@bench_app.command("trace")
def bench_trace(
    out_file: Annotated[Path, typer.Option("--out", help="where to write the .npz trace")],
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    steps: Annotated[int, typer.Option(min=1)] = 5,
) -> None:
    """Record sa_mppi engine steps from a fixed seed and state (for `bench controllers --check`)."""
    import numpy as np

    from harness import bench

    out_file.parent.mkdir(parents=True, exist_ok=True)
    trace = bench.engine_trace(device, steps=steps)
    np.savez(out_file, samples=trace["samples"], costs=trace["costs"], weights=trace["weights"], out=trace["out"])
    out.print(f"wrote {out_file}", highlight=False)


@bench_app.command("guidance")
def bench_guidance(
    solver: Annotated[list[str] | None, typer.Option(help="gn, fatrop, ipopt, sqp (default: gn)")] = None,
    solves: Annotated[int, typer.Option(min=10, help="timed solves per solver")] = 200,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
) -> None:
    """Time the NMPC guidance solve (2.0 s horizon, 20 steps): median and p99 in ms."""
    import json
    import os

    from controller.nmpc import SOLVERS
    from harness import bench

    names = tuple(solver) if solver else ("gn",)
    bad = [n for n in names if n not in SOLVERS]
    if bad:
        _fail_input([f"--solver: unknown {', '.join(bad)} (known: {', '.join(SOLVERS)})"])
    rows = bench.bench_guidance(names, solves)
    table = Table(title=f"NMPC solve, {os.cpu_count()} CPUs, {bench.machine()}")
    for col in ("solver", "solves", "median ms", "p99 ms", "max ms", "failures"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r.solver, str(r.solves), f"{r.median_ms:.2f}", f"{r.p99_ms:.2f}", f"{r.max_ms:.2f}", str(r.failures)
        )
    out.print(table)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "command": f"sampi bench guidance --solves {solves} " + " ".join(f"--solver {n}" for n in names),
            "date": _dt.datetime.now().isoformat(timespec="seconds"),
            "machine": bench.machine(),
            "cpus": os.cpu_count(),
            "results": [r.__dict__ for r in rows],
        }
        json_out.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    app()
