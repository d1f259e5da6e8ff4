"""sampi: fly scenario files against a simulated PX4-like quadrotor and judge them.

A thin typer layer over the harness: parse, call, print, exit with the verdict.
Exit codes: 0 every gate passed, 1 a gate failed or the flight did not complete, 2 invalid input
(nothing flown, nothing written), 130 Ctrl-C, 143 SIGTERM (both write what was flown).
"""

from __future__ import annotations

import datetime as _dt
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table
from typer.core import TyperGroup

from harness import one_blas_thread
from harness.texttable import TextTable

one_blas_thread()  # before anything loads numpy



class _Group(TyperGroup):
    """A command list with each command's whole first sentence (click cuts it at the help's width
    with '...')."""

    def format_commands(self, ctx: Any, formatter: Any) -> None:
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is not None and not cmd.hidden:
                rows.append((name, cmd.get_short_help_str(limit=sys.maxsize)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _wrap_at_spaces_only() -> None:
    """click wraps help text at hyphens too (`[default: no-` / `realtime-guidance]`, `(one-` /
    `sided)`): its wrapper, wherever this typer keeps click, breaks lines at spaces only."""
    import importlib

    for name in ("typer._click._textwrap", "click._textwrap"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        base = module.TextWrapper
        if getattr(base, "spaces_only", False):
            continue

        class SpacesOnly(base):  # type: ignore[misc, valid-type]
            spaces_only = True

            def __init__(self, *args: Any, **kwargs: Any) -> None:
                kwargs.setdefault("break_on_hyphens", False)
                super().__init__(*args, **kwargs)

        setattr(module, "TextWrapper", SpacesOnly)  # noqa: B010


_wrap_at_spaces_only()

EXIT_PASS, EXIT_FAIL, EXIT_INVALID, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


# click's exceptions as typer raises them (typer >= 0.22 carries its own copy of click)
_CLICK_ERRORS: Any = sys.modules[typer.BadParameter.__module__]


def usage_error_line(e: Any) -> str:
    """A usage error (an unknown option, a value of the wrong type or out of range, a missing
    argument) as the project's one line: `error: --seed: <why> (got 'abc')`."""
    missing = type(e).__name__ == "MissingParameter"
    if isinstance(e, _CLICK_ERRORS.BadParameter) and not missing and (e.param is not None or e.param_hint is not None):
        hint = e.param_hint if e.param_hint is not None else (e.param.opts or [e.param.human_readable_name])
        name = (hint if isinstance(hint, str) else " / ".join(hint)).replace("'", "")
        cause = e.__cause__
        got = ""
        if cause is not None and hasattr(cause, "errors"):  # typer's coercion through pydantic: the input
            inputs = [err.get("input") for err in cause.errors() if "input" in err]
            got = f" (got {inputs[0]!r})" if inputs else ""
        return f"error: {name}: {e.message}{got}"
    where = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
    return f"error: {e.format_message()}{where}"


class _Commands(_Group):
    """The command group. Click's usage errors, which typer draws as a boxed panel under the usage
    text, are one `error:` line and exit 2 here, like every other invalid input."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        kw = {"args": args, "prog_name": prog_name, "complete_var": complete_var,
              "windows_expand_args": windows_expand_args, **extra}  # fmt: skip
        if not standalone_mode:
            return super().main(standalone_mode=False, **kw)
        try:
            rv = super().main(standalone_mode=False, **kw)
        except _CLICK_ERRORS.UsageError as e:
            if type(e).__name__ == "NoArgsIsHelpError":  # the help is printed already
                sys.exit(e.exit_code)
            sys.stderr.write(usage_error_line(e) + "\n")
            sys.exit(EXIT_INVALID)
        except _CLICK_ERRORS.ClickException as e:
            e.show()
            sys.exit(e.exit_code)
        except (typer.Abort, getattr(_CLICK_ERRORS, "Abort", typer.Abort)):
            sys.stderr.write("Aborted!\n")
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


# The help is click's plain text (rich_markup_mode=None): rich's panels cut option names in a
# narrow terminal (`--realtime-guida…`) and print `<bool>` beside every flag.
app = typer.Typer(
    cls=_Commands,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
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


def _bench_record(command: str, **fields: object) -> dict[str, object]:
    """A bench result as BENCHMARKS.md wants it: the command, the date, the machine, its CPUs and
    load, then the bench's own fields."""
    import os

    from harness import bench

    return {
        "command": command,
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "machine": bench.machine(),
        "cpus": os.cpu_count(),
        "load": bench.load(),
        **fields,
    }


def _machine_line() -> str:
    """What every bench table's title says of the machine: its CPUs, load and kind."""
    import os

    from harness import bench

    return f"{os.cpu_count()} CPUs, load {bench.load()}, {bench.machine()}"


def _write_json(path: Path, payload: dict[str, object]) -> None:
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2) + "\n")


def print_table(title: str, columns: tuple[str, ...] | list[str], rows: list[list[str]]) -> None:
    """A rich table on a terminal, plain text lines otherwise (rows may hold rich markup)."""
    _render(title, tuple(columns), rows, [[_plain(v) for v in r] for r in rows])


def show_table(table: TextTable) -> None:
    """A harness table (plain text): its verdict words coloured on a terminal."""
    from rich.markup import escape

    def colour(cell: str) -> str:
        word, sep, rest = cell.partition(" ")
        c = _COLOURS.get(word)
        return f"[{c}]{escape(word)}[/]{sep}{escape(rest)}" if c else escape(cell)

    _render(table.title, table.columns, [[colour(c) for c in r] for r in table.rows], table.rows)


_COLOURS = {"pass": "green", "FAIL": "red", "WARN": "yellow", "REGRESSION": "red", "WORSE": "red"}


def _render(title: str, columns: tuple[str, ...], rich_rows: list[list[str]], plain_rows: list[list[str]]) -> None:
    """On a terminal a rich table whose columns are never narrower than their longest word (a run id,
    a metric name is never cut with an ellipsis: long text wraps in its column), or, where its
    borders leave too little room, the plain lines at the terminal's width; elsewhere the plain
    lines (harness.texttable) at most COLUMNS wide, else DEFAULT_WIDTH."""
    import os

    from harness.texttable import DEFAULT_WIDTH, TextTable, column_widths, plain_lines

    plain_rows = [[str(c) for c in r] for r in plain_rows]
    if out.is_terminal:
        room = out.width - 3 * len(columns) - 1  # the cells' padding and the borders
        widths = column_widths(columns, plain_rows, room)
        if sum(widths) <= room:
            table = Table(title=title, show_header=True)
            for col, n in zip(columns, widths, strict=True):
                table.add_column(col, width=n, overflow="fold")
            for row in rich_rows:
                table.add_row(*row)
            out.print(table)
            return
    cols = os.environ.get("COLUMNS", "")
    width = out.width if out.is_terminal else int(cols) if cols.isdigit() and int(cols) > 0 else DEFAULT_WIDTH
    for line in plain_lines(TextTable(title, columns, plain_rows), width):
        out.print(line, highlight=False, markup=False, soft_wrap=True)


def _plain(text: str) -> str:
    """Text without rich markup tags such as [green]...[/]."""
    from rich.text import Text

    return Text.from_markup(str(text)).plain


def _exit_now(code: int) -> None:
    """Exit at once after a stopped suite: everything is written and flushed, and the worker pool's
    management thread, whose workers were terminated, can otherwise hold the interpreter's exit
    (seen once: a --jobs 2 suite of Warp controllers that printed its summary after Ctrl-C and did
    not exit; not reproduced in a test)."""
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _fail_input(messages: list[str]) -> None:
    for m in messages:
        console.print(f"[red]error:[/] {m}", highlight=False, soft_wrap=True)
    raise typer.Exit(EXIT_INVALID)


def _warn(lines: tuple[str, ...] | list[str]) -> None:
    for line in lines:
        console.print(f"[yellow]warning:[/] {line}", highlight=False, soft_wrap=True)


def _check_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse an output folder that cannot be written, before anything is built or flown (exit 2).
    Nothing is created here."""
    if out_dir.exists() and not out_dir.is_dir():
        _fail_input([f"--out {out_dir}: exists and is not a folder"])
    for parent in out_dir.parents:
        if parent.exists() and not parent.is_dir():
            _fail_input([f"--out {out_dir}: {parent} is a file, not a folder"])
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        _fail_input([f"--out {out_dir}: the folder is not empty; pass --force to overwrite it or choose another"])
    _probe_write(out_dir, f"--out {out_dir}")


def _probe_write(folder: Path, what: str) -> None:
    """A real write in the nearest existing folder of `folder` (permission bits say nothing for
    root or a read-only mount); exit 2 naming `what` when it fails. Nothing is left behind."""
    import os
    import tempfile

    existing = next(p for p in (folder, *folder.parents, Path(".")) if p.exists())
    try:
        fd, probe = tempfile.mkstemp(prefix=".sampi-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        _fail_input([f"{what}: cannot write in {existing}: {e.strerror or e}"])


def _check_out_file(path: Path | None, flag: str) -> None:
    """Refuse a file to be written at the end (--json, --junit, ...) that cannot be, before anything
    runs (exit 2): a folder, a path under a file, an unwritable place. Nothing is created."""
    if path is None:
        return
    if path.is_dir():
        _fail_input([f"{flag} {path}: is a folder; give the file's name"])
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            _fail_input([f"{flag} {path}: {parent} is a file, not a folder"])
    _probe_write(path.parent, f"{flag} {path}")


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
    rig: Annotated[
        str | None, typer.Option(help="override the scenario's rig: a name in fixtures/rigs/ or a rig file")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda:0 (for the Warp controllers)")] = "cpu",
    force: Annotated[bool, typer.Option("--force", help="overwrite a non-empty --out folder")] = False,
    view: Annotated[str | None, VIEW_OPTION] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
    backend: Annotated[str, typer.Option(help="sim (in-process) or mavlink (a PX4 at --connect)")] = "sim",
    connect: Annotated[
        str | None, typer.Option(help="--backend mavlink: MAVSDK URL (default: the rig's, else udpin://127.0.0.1:14540)")
    ] = None,
    mocap: Annotated[str | None, typer.Option(help="--backend mavlink: mocap stream, udpin://HOST:PORT")] = None,
    force_preflight: Annotated[
        bool, typer.Option("--force-preflight", help="--backend mavlink: fly even when a preflight check fails")
    ] = False,
    preflight_limits: Annotated[
        Path | None, typer.Option(help="--backend mavlink: the preflight's thresholds (YAML)")
    ] = None,
    junit: Annotated[Path | None, typer.Option(help="also write JUnit XML here (a case a gate, and the flight)")] = (
        None
    ),
) -> None:
    """Fly SCENARIO in simulated time, write the logs and report, exit with the verdict."""
    from harness.scenario_io import ScenarioError, apply_overrides, load_scenario

    if not (device == "cpu" or device.startswith("cuda")):
        _fail_input([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    try:
        loaded, overrides = apply_overrides(
            load_scenario(scenario), controller=controller, seed=seed, duration_s=duration, rig=rig
        )
    except ScenarioError as e:
        _fail_input(e.messages)
    scn = loaded.scenario
    _warn(loaded.warnings)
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
    from harness.junit import check_junit_path, run_cases, write_junit

    if check_junit_path(junit):
        _fail_input([check_junit_path(junit)])
    if view is not None:
        from harness.record.live import LiveViewError, check_target

        try:
            check_target(view)
        except LiveViewError as e:
            _fail_input([str(e)])
    if backend != "sim":  # the vehicle over MAVLink: harness.mavlink.backend does the run
        if backend != "mavlink":
            _fail_input([f"--backend: must be sim or mavlink (got {backend!r})"])
        # a rig file may name its real rig's connection: what the command line leaves out comes from it
        conn = getattr(scn.rig, "connection", None)
        connect = connect or (conn.connect if conn is not None else None) or "udpin://127.0.0.1:14540"
        mocap = mocap or (conn.mocap if conn is not None else None)
        if conn is not None and conn.preflight_limits and preflight_limits is None:
            preflight_limits = Path(conn.preflight_limits)
        from harness.mavlink.backend import run_command
        from harness.preflight import PreflightInputError, RunGate

        try:
            gate = RunGate(loaded, str(scenario), device, out_dir, force_preflight, preflight_limits,
                           echo=lambda line: out.print(line, highlight=False, soft_wrap=True))  # fmt: skip
        except PreflightInputError as e:
            _fail_input(str(e).splitlines())
        code, lines = run_command(loaded, overrides, str(scenario), out_dir, device, connect, mocap, sys.argv, gate,
                                  echo=lambda line: out.print(line, highlight=False, soft_wrap=True))  # fmt: skip
        for line in lines:
            if isinstance(line, TextTable):
                show_table(line)
            else:
                (console if code == EXIT_INVALID else out).print(line, highlight=False, soft_wrap=True)
        if junit is not None and (out_dir / "summary.json").is_file():  # a flight was flown and recorded
            import json

            summary = json.loads((out_dir / "summary.json").read_text())
            problem = write_junit(junit, f"sampi run {scn.name}", run_cases(summary), float(summary.get("flown_s", 0)))
            if problem:
                console.print(f"[yellow]warning:[/] could not write {problem}", highlight=False, soft_wrap=True)
        raise typer.Exit(code)
    try:
        flight = build(loaded, device=device)
    except FlightBuildError as e:
        _fail_input([f"{scenario}: {e}"])
    live = None
    if view is not None:  # spawned or connected before --out is made: a viewer that fails leaves nothing
        from harness.record.live import LiveView, LiveViewError
        from harness.trajectories import ref_window

        ref_path = ref_window(flight.trajectory, 0.0, max(1, round(scn.duration_s * 20)), 0.05).pos_w_m
        try:
            live = LiveView(view, f"{scn.name}-{scn.controller.type}-{scn.seed}", ref_path)
        except LiveViewError as e:
            flight.controller.close()
            _fail_input([str(e)])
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

    def tick(t: float, x: Any, ref: Any) -> None:
        if live is not None:
            live.tick(t, x, ref, float(((x[0] - ref[0]) ** 2 + (x[1] - ref[1]) ** 2 + (x[2] - ref[2]) ** 2) ** 0.5))

    from harness.disturbances import active_windows
    from harness.record import RrdWriter

    # run.rrd's process, its imports while the flight flies (write_all closes it; it ends with
    # this process if anything stops the run before the records)
    rrd_writer = RrdWriter.start()
    with progress:
        task = progress.add_task("fly", total=scn.duration_s)
        log = fly(flight, on_progress=lambda t: progress.update(task, completed=t), on_tick=tick if live else None)
    metrics = compute_metrics(log)
    verdict = judge(metrics, scn.gates_for())
    extra = {
        "scenario_file": str(scenario),
        "device": device,
        "disturbance_windows": active_windows(list(scn.disturbances), scn.duration_s),
        "provenance": provenance(sys.argv, overrides),
    }
    summary = summary_dict(log, metrics, verdict, scn.duration_s, extra=extra)
    problems = write_all(out_dir, log, summary, rrd_writer)
    if junit is not None:
        problems += [p for p in [write_junit(junit, f"sampi run {scn.name}", run_cases(summary), metrics.flown_s)] if p]
    if live is not None:
        try:
            live.finish(summary, log.t_s)
        except Exception as e:
            problems.append(f"live view: {type(e).__name__}: {e}")
    for p in problems:
        console.print(f"[yellow]warning:[/] could not write {p}", highlight=False, soft_wrap=True)

    show_table(verdict.table(scn.name))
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
        _warn(loaded.warnings)
        s = loaded.scenario
        out.print(f"ok  {path}: {s.name}, {s.trajectory.type}, {s.controller.type}, {s.duration_s} s", highlight=False)
    raise typer.Exit(EXIT_INVALID if bad else EXIT_PASS)


@app.command("list")
def list_types(
    role: Annotated[
        str | None,
        typer.Argument(help="controllers, plants, trajectories, disturbances, rig_parts or rigs (left out: all)"),
    ] = None,
) -> None:
    """The types a scenario can name, with what each is, the extra it needs and where it comes from
    (sampi, or another package's entry point)."""
    from harness.catalog import COLUMNS, FILE_ROLES, ROLES, listing

    roles = [*ROLES, *FILE_ROLES]
    if role is not None and role not in roles:
        _fail_input([f"ROLE: must be one of {', '.join(roles)} (got {role!r})"])
    for name in [role] if role else roles:
        print_table(name, COLUMNS, listing(name))


@app.command()
def schema(
    out_file: Annotated[Path | None, typer.Option("--out", help="write it to this file (default: print it)")] = None,
) -> None:
    """The JSON Schema of a scenario file (for editors: yaml-language-server's `$schema`), with
    every registered controller, plant, trajectory and disturbance."""
    import json

    from harness.catalog import scenario_schema

    text = json.dumps(scenario_schema(), indent=2) + "\n"
    if out_file is None:
        sys.stdout.write(text)
        raise typer.Exit(EXIT_PASS)
    if out_file.is_dir():
        _fail_input([f"--out {out_file}: is a folder; give a file name (e.g. {out_file / 'scenario.schema.json'})"])
    try:
        out_file.parent.mkdir(parents=True, exist_ok=True)
        out_file.write_text(text)
    except OSError as e:
        _fail_input([f"--out {out_file}: cannot write it: {e.strerror or e}"])
    out.print(f"wrote {out_file}", highlight=False)


bench_app = typer.Typer(cls=_Group, no_args_is_help=True, help="Benchmarks: timings are measured here, never in tests.")
app.add_typer(bench_app, name="bench")
_LAUNCH_OPTION = typer.Option(
    help="a launch choice of the Warp engine, NAME=on|off (repeatable; names: the controller's `launches` "
    "fields: fused_sampling, fused_prepare, post_partials, mapped_output, early_output)",
)


def _launch_choices(items: list[str] | None) -> dict[str, bool] | None:
    """--launch NAME=on|off items as {name: bool}; a bad item is an input error (exit 2)."""
    from controller.mppi_launches import Launches

    if not items:
        return None
    known = list(Launches.model_fields)
    out: dict[str, bool] = {}
    errors = []
    for item in items:
        name, _, value = item.partition("=")
        if name not in known:
            errors.append(f"--launch: unknown {name!r} (known: {', '.join(known)})")
        elif value not in ("on", "off"):
            errors.append(f"--launch: {item!r}: the value must be on or off")
        else:
            out[name] = value == "on"
    if not errors:
        from pydantic import ValidationError

        try:
            Launches.model_validate(out)
        except ValidationError as e:  # a combination the engine cannot launch
            errors = [f"--launch: {err['msg'].removeprefix('Value error, ')}" for err in e.errors()]
    if errors:
        _fail_input(errors)
    return out


def _check_bench_device(device: str) -> None:
    """--device: cpu or cuda[:N], and there on this machine (exit 2 before anything is timed)."""
    from harness import bench

    if not (device == "cpu" or device.startswith("cuda")):
        _fail_input([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    problem = bench.device_problem(device)
    if problem:
        _fail_input([f"--device {device}: {problem}"])


def _read_trace(path: Path | None) -> dict[str, Any] | None:
    """The trace of `--check` (from `sampi bench trace`), read before anything is timed."""
    if path is None:
        return None
    import numpy as np

    not_a_trace = f"--check {path}: not a `sampi bench trace` file (an .npz of samples, costs, weights, out)"
    try:
        data = np.load(path, allow_pickle=False)
    except OSError as e:
        _fail_input([f"--check {path}: cannot read it: {e.strerror or e}"])
    except (ValueError, EOFError):
        _fail_input([not_a_trace])
    if not hasattr(data, "files"):
        _fail_input([not_a_trace])
    with data:
        trace = {k: data[k] for k in data.files}
    missing = [k for k in ("samples", "costs", "weights", "out") if k not in trace]
    if missing:
        _fail_input([f"--check {path}: not a `sampi bench trace` file (no {', '.join(missing)})"])
    return trace


@bench_app.command("controllers")
def bench_controllers(
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    controller: Annotated[list[str] | None, typer.Option(help="controller types (default: all)")] = None,
    steps: Annotated[int, typer.Option(min=10, help="timed steps per controller")] = 300,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
    check: Annotated[
        Path | None, typer.Option(help="compare sa_mppi engine steps with a trace from `sampi bench trace`")
    ] = None,
    realtime_guidance: Annotated[
        bool, typer.Option(help="sa_mppi with its NMPC process beside it, paced to the wall clock")
    ] = False,
    paced: Annotated[
        bool, typer.Option(help="each step at its 10 ms tick after a sleep, as in a realtime flight")
    ] = False,
    peer: Annotated[bool, typer.Option(help="also time pytorch_mppi (when torch and pytorch_mppi import)")] = True,
    launch: Annotated[list[str] | None, _LAUNCH_OPTION] = None,
) -> None:
    """Time each controller's step after a warm-up: median, p99 and max in ms, with K, L, N and
    memory."""

    from controller.registry import CONTROLLERS
    from harness import bench

    _check_bench_device(device)
    _check_out_file(json_out, "--json")
    trace = _read_trace(check)
    names = tuple(controller) if controller else bench.DEFAULT_CONTROLLERS
    if controller is None:
        import importlib.util

        if importlib.util.find_spec("casadi") is None:  # l1_mpc needs CasADi (the nmpc extra)
            names = tuple(n for n in names if n != "l1_mpc")
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        _fail_input([f"--controller: unknown {', '.join(unknown)} (known: {', '.join(CONTROLLERS)})"])
    launches = _launch_choices(launch)
    rows = bench.bench_controllers(
        device=device, names=names, steps=steps, realtime_guidance=realtime_guidance, launches=launches,
        paced=paced,
    )
    title = f"controller step, {device}, {_machine_line()}" + (
        ", sa_mppi with its NMPC process" if realtime_guidance else ""
    ) + (", paced at 10 ms" if paced or realtime_guidance else "")
    if launches:
        title += ", launches " + ", ".join(f"{k}={'on' if v else 'off'}" for k, v in launches.items())
    cols = ("controller", "device", "K", "L", "N", "median ms", "p99 ms", "max ms", "engine median", "engine p99",
            "buffers MiB", "RSS MiB")  # fmt: skip
    table_rows = [
        [
            r.controller, r.device, str(r.K or "-"), str(r.L or "-"), str(r.N or "-"),
            f"{r.median_ms:.3f}", f"{r.p99_ms:.3f}", f"{r.max_ms:.3f}",
            "-" if r.engine_median_ms is None else f"{r.engine_median_ms:.3f}",
            "-" if r.engine_p99_ms is None else f"{r.engine_p99_ms:.3f}",
            "-" if r.buffers_mib is None else f"{r.buffers_mib:.2f}", f"{r.peak_rss_mib:.0f}",
        ]
        for r in rows
    ]  # fmt: skip
    print_table(title, cols, table_rows)
    result = _bench_record(
        f"sampi bench controllers --device {device} --steps {steps}"
        + (" --realtime-guidance" if realtime_guidance else "")
        + (" --paced" if paced else "")
        + "".join(f" --launch {x}" for x in launch or []),
        results=bench.as_dicts(rows),
    )
    ratio = bench.sa_vs_mppi(rows)
    if ratio is not None:
        out.print(f"SA-MPPI faster than MPPI by {ratio['median']:.2f}x (median), {ratio['p99']:.2f}x (p99)")
        result["sa_mppi_speedup"] = ratio
    if peer:
        try:
            peers = bench.bench_peer(device, steps=min(steps, 200))
        except Exception as e:  # the peer's failure is reported, ours stand
            peers = []
            console.print(f"[red]pytorch_mppi failed:[/] {type(e).__name__}: {e}", highlight=False)
        if peers is None:
            out.print("pytorch_mppi: not importable here (torch, pytorch_mppi); skipped", highlight=False)
        else:
            ours = {r.controller: r.median_ms for r in rows}
            for p in peers:
                mine = ours.get(p["ours"])
                rel = "" if mine is None else f"; {p['ours']} {mine:.3f} ms: {p['median_ms'] / mine:.1f}x ours"
                text = f"pytorch_mppi {p['label']} on {device}: {p['median_ms']:.3f} ms median{rel}"
                out.print(text, highlight=False)
            result["pytorch_mppi"] = peers
    if check is not None and trace is not None:
        diff = bench.compare_traces(trace, bench.engine_trace(device, steps=len(trace["out"])))
        out.print(f"sa_mppi engine on {device} vs the trace {check}: {diff}", highlight=False)
        result["trace_comparison"] = {"trace": str(check), **diff}
    if json_out is not None:
        _write_json(json_out, result)


@bench_app.command("profile")
def bench_profile(
    controller: Annotated[str, typer.Option(help="an MPPI-family controller")] = "sa_mppi",
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    repeats: Annotated[int, typer.Option(min=10)] = 200,
    launch: Annotated[list[str] | None, _LAUNCH_OPTION] = None,
) -> None:
    """Median ms of the parts of one control step (where the time goes); on CUDA also the device
    time of each launch and of the whole graph."""
    from harness import bench

    if controller not in ("mppi", "l1_mppi", "sa_mppi"):
        _fail_input([f"--controller: {controller!r} has no Warp engine (mppi, l1_mppi, sa_mppi)"])
    _check_bench_device(device)
    launches = _launch_choices(launch)
    res = bench.profile_step(controller, device, repeats, launches)
    steps = res.pop("rollout_steps")
    for key, ms in res.items():
        out.print(f"{key:24s} {ms:8.3f} ms", highlight=False)
    out.print(
        f"rollout kernel per model step: {res['rollout_kernel'] / steps * 1e6:.1f} ns ({steps:.0f} steps)",
        highlight=False,
    )
    if device.startswith("cuda"):  # where the device time of the step goes, launch by launch
        for key, ms in bench.launch_times(controller, device, launches=launches).items():
            out.print(f"device {key[:40]:40s} {ms * 1e3:8.2f} us", highlight=False)


@bench_app.command("trace")
def bench_trace(
    out_file: Annotated[Path, typer.Option("--out", help="where to write the .npz trace")],
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    steps: Annotated[int, typer.Option(min=1)] = 5,
) -> None:
    """Record sa_mppi engine steps from a fixed seed and state (for `bench controllers --check`)."""
    import numpy as np

    from harness import bench

    _check_bench_device(device)
    _check_out_file(out_file, "--out")
    trace = bench.engine_trace(device, steps=steps)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out_file, samples=trace["samples"], costs=trace["costs"], weights=trace["weights"], out=trace["out"])
    out.print(f"wrote {out_file}", highlight=False)


@bench_app.command("guidance")
def bench_guidance(
    solver: Annotated[list[str] | None, typer.Option(help="gn, fatrop, ipopt, sqp (default: gn)")] = None,
    solves: Annotated[int, typer.Option(min=10, help="timed solves per solver")] = 200,
    compiled: Annotated[
        bool, typer.Option(help="gn: its model functions compiled to C (--no-compiled: interpreted)")
    ] = True,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
) -> None:
    """Time the NMPC guidance solve (2.0 s horizon, 20 steps): median and p99 in ms."""

    from controller.nmpc import SOLVERS
    from harness import bench

    names = tuple(solver) if solver else ("gn",)
    bad = [n for n in names if n not in SOLVERS]
    if bad:
        _fail_input([f"--solver: unknown {', '.join(bad)} (known: {', '.join(SOLVERS)})"])
    _check_out_file(json_out, "--json")
    rows = bench.bench_guidance(names, solves, compiled=compiled)
    print_table(
        f"NMPC solve, {_machine_line()}",
        ("solver", "solves", "median ms", "p99 ms", "max ms", "failures", "functions"),
        [[r.solver, str(r.solves), f"{r.median_ms:.2f}", f"{r.p99_ms:.2f}", f"{r.max_ms:.2f}", str(r.failures),
          r.functions] for r in rows],
    )  # fmt: skip
    if json_out is not None:
        command = (f"sampi bench guidance --solves {solves} " + " ".join(f"--solver {n}" for n in names)
                   + ("" if compiled else " --no-compiled"))  # fmt: skip
        _write_json(json_out, _bench_record(command, results=[r.__dict__ for r in rows]))


@bench_app.command("flight")
def bench_flight(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML file")] = Path(
        "scenarios/star_composite_sa_mppi.yaml"
    ),
    duration: Annotated[float | None, typer.Option(help="override duration_s (default 20 s)")] = 20.0,
    device: Annotated[str, typer.Option(help="cpu or cuda:0 (for the Warp controllers)")] = "cpu",
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
) -> None:
    """Fly a scenario in simulated time with its records, as `sampi run` does: the wall time, the
    real-time factor and where the time goes."""

    from harness import bench
    from harness.flight import FlightBuildError
    from harness.scenario_io import ScenarioError

    if not (device == "cpu" or device.startswith("cuda")):
        _fail_input([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    _check_out_file(json_out, "--json")
    try:
        r = bench.bench_flight(scenario, duration, device)
    except ScenarioError as e:
        _fail_input(e.messages)
    except FlightBuildError as e:
        _fail_input([f"{scenario}: {e}"])
    print_table(
        f"{r.scenario} ({r.controller}, {r.plant}, {device}), {_machine_line()}",
        ("part", "s", "share"),
        [[part, f"{sec:.3f}", f"{100 * sec / r.wall_s:.0f} %"] for part, sec in r.parts_s.items()],
    )
    out.print(
        f"{r.simulated_s:.1f} s simulated in {r.wall_s:.2f} s of wall time (flight {r.fly_s:.2f} s, records "
        f"{r.records_s:.2f} s): {r.real_time_factor:.2f}x real time; {r.exit_status}; controller step median "
        f"{r.step_ms['median']:.3f} ms; the flight used {r.fly_cpu_s:.2f} CPU s in this process "
        f"(OPENBLAS_NUM_THREADS={r.blas_threads})",
        highlight=False,
    )
    if json_out is not None:
        command = f"sampi bench flight {scenario} --duration {duration} --device {device}"
        _write_json(json_out, _bench_record(command, result=r.__dict__))


@bench_app.command("batch")
def bench_batch(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML file")] = Path("scenarios/circle_wind.yaml"),
    vehicles: Annotated[str, typer.Option(help="comma list of batch sizes B")] = "1,10,100",
    controller: Annotated[str | None, typer.Option(help="replace the scenario's controller (its defaults)")] = None,
    duration: Annotated[float | None, typer.Option(help="override duration_s (default 20 s)")] = 20.0,
    device: Annotated[str, typer.Option(help="cpu or cuda:0")] = "cpu",
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
) -> None:
    """Fly B copies of a scenario (seeds seed, seed+1 and on) in lockstep as one batch: simulated
    flight-seconds per wall second in the steady state (compilation and graph capture timed apart),
    memory per vehicle, and one control tick's time by part."""
    from harness import bench
    from harness.core.batch import BatchBuildError
    from harness.scenario_io import ScenarioError

    _check_bench_device(device)
    try:
        sizes = [int(v) for v in vehicles.split(",")]
    except ValueError:
        _fail_input([f"--vehicles: a comma list of whole numbers (got {vehicles!r})"])
    if not sizes or min(sizes) < 1:
        _fail_input([f"--vehicles: each at least 1 (got {vehicles!r})"])
    _check_out_file(json_out, "--json")
    try:
        rows = bench.bench_batch(scenario, sizes, duration, device, controller=controller)
    except ScenarioError as e:
        _fail_input(e.messages)
    except BatchBuildError as e:
        _fail_input([str(e) if str(e).startswith(str(scenario)) else f"{scenario}: {e}"])
    r0 = rows[0]
    parts = list(r0.parts_ms)
    print_table(
        f"{r0.scenario} ({r0.controller}, {r0.plant}, {device}), {_machine_line()}",
        ("B", "flight-s/s", "first fly s", "MiB/vehicle", *[f"{p} ms" for p in parts]),
        [[str(r.vehicles), f"{r.flight_s_per_s:.1f}", f"{r.first_fly_s:.2f}",
          f"{r.memory_bytes_per_vehicle / 2**20:.3f}", *[f"{r.parts_ms.get(p, 0.0):.3f}" for p in parts]]
         for r in rows],
    )  # fmt: skip
    for r in rows:
        gpu = "" if r.gpu_used_mib is None else (f", device memory {r.gpu_used_mib:.1f} MiB in use (the process's "
                                                  f"high mark {r.gpu_high_mib or 0.0:.0f} MiB)")
        out.print(f"B = {r.vehicles}: {r.flight_s:.0f} flight-s in {r.fly_s:.2f} s ({r.completed} completed); build "
                  f"{r.build_s:.2f} s, capture {r.capture_s:.2f} s, graph {'yes' if r.graph else 'no'}{gpu}",
                  highlight=False)  # fmt: skip
    if json_out is not None:
        ctrl = f" --controller {controller}" if controller else ""
        command = f"sampi bench batch {scenario} --vehicles {vehicles}{ctrl} --duration {duration} --device {device}"
        _write_json(json_out, _bench_record(command, results=[r.__dict__ for r in rows]))


@bench_app.command("jitter")
def bench_jitter(
    seconds: Annotated[float, typer.Option(min=0.1, help="how long to run the loop")] = 60.0,
    period_ms: Annotated[float, typer.Option(min=1.0, help="the loop's period")] = 10.0,
    work_ms: Annotated[float, typer.Option(min=0.0, help="busy work in each tick")] = 1.5,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the result as JSON")] = None,
) -> None:
    """How late a bare paced loop's ticks start on this machine (what the OS and the machine add
    to every realtime flight, with no controller in it): lateness median, p99, max, in ms."""

    from harness import bench

    if work_ms >= period_ms:
        _fail_input([f"--work-ms {work_ms}: must be shorter than --period-ms {period_ms}"])
    _check_out_file(json_out, "--json")
    j = bench.bench_jitter(seconds, period_ms / 1e3, work_ms)
    print_table(
        f"paced loop, {_machine_line()}",
        ("ticks", "period ms", "work ms", "late median ms", "late p99 ms", "late max ms", "max at s", "late > period"),
        [[str(j.ticks), f"{j.period_ms:g}", f"{j.work_ms:g}", f"{j.median_ms:.3f}", f"{j.p99_ms:.3f}",
          f"{j.max_ms:.2f}", f"{j.max_at_s:.2f}", str(j.over_period)]],
    )  # fmt: skip
    if json_out is not None:
        command = f"sampi bench jitter --seconds {seconds:g} --period-ms {period_ms:g} --work-ms {work_ms:g}"
        _write_json(json_out, _bench_record(command, result=j.__dict__))


@bench_app.command("plants")
def bench_plants(
    plant: Annotated[list[str] | None, typer.Option(help="plants to time (default: every registered one)")] = None,
    steps: Annotated[int, typer.Option(min=100, help="timed steps per plant")] = 3000,
    json_out: Annotated[Path | None, typer.Option("--json", help="also write the results as JSON")] = None,
    differences: Annotated[bool, typer.Option(help="also measure what each plant makes of wind and a rate step")] = (
        True
    ),
) -> None:
    """Time one 1 kHz plant step (rate loop, mixer, the plant's physics): median and p99 in ms."""

    from harness import bench_plants
    from harness.plants import PLANTS

    names = tuple(plant) if plant else PLANTS.names()
    bad = [n for n in names if n not in PLANTS]
    if bad:
        _fail_input([f"--plant: unknown {', '.join(bad)} (known: {', '.join(PLANTS.names())})"])
    _check_out_file(json_out, "--json")
    rows = bench_plants.bench_plants(names, steps)
    print_table(
        f"plant step (1 kHz), {_machine_line()}",
        ("plant", "steps", "median ms", "p99 ms", "max ms", "note"),
        [[r.plant, str(r.steps), f"{r.median_ms:.3f}", f"{r.p99_ms:.3f}", f"{r.max_ms:.3f}", r.note] for r in rows],
    )
    diffs = bench_plants.plant_differences() if differences else []
    if diffs:
        print_table(
            "the same air and command on each plant: 3 m/s wind at hover thrust, 2 rad/s roll-rate step",
            ("plant", "aero", "wind force x N", "wind force z N", "hover rotor speed rad/s", "roll t90 s",
             "roll overshoot"),
            [[d.plant, d.aero, f"{d.drag_x_n:.4f}", f"{d.lift_z_n:.4f}",
              "-" if d.hover_rotor_speed_radps is None else f"{d.hover_rotor_speed_radps:.1f}",
              f"{d.roll_t90_s:.3f}", f"{100 * d.roll_overshoot:.1f} %"] for d in diffs],
        )  # fmt: skip
    if json_out is not None:
        command = f"sampi bench plants --steps {steps} " + " ".join(f"--plant {n}" for n in names)
        _write_json(
            json_out,
            _bench_record(command, differences=[d.__dict__ for d in diffs], results=bench_plants.as_dicts(rows)),
        )


@app.command()
def suite(
    paths: Annotated[list[Path] | None, typer.Argument(help="scenario YAML files or folders of them")] = None,
    controllers: Annotated[str | None, typer.Option(help="comma list of controller types (default: each file's)")] = (
        None
    ),
    plants: Annotated[str | None, typer.Option(help="comma list of plant types (default: each file's)")] = None,
    seeds: Annotated[int | None, typer.Option(help="N seeds: each scenario's seed and the N-1 after it")] = None,
    seed_list: Annotated[str | None, typer.Option(help="comma list of seeds, e.g. 1,2,3")] = None,
    sweep: Annotated[list[str] | None, typer.Option(help="key=v1,v2 (a dotted scenario field); repeatable")] = None,
    duration: Annotated[float | None, typer.Option(help="override every scenario's duration_s")] = None,
    jobs: Annotated[int, typer.Option(help="worker processes (local) or CPUs of a local Ray instance")] = 2,
    executor: Annotated[str, typer.Option(help="local, ray or batch (lockstep vehicles on --device)")] = "local",
    ray_address: Annotated[str | None, typer.Option(help="auto, HOST:PORT or ray://HOST:PORT (default: local)")] = None,
    batch: Annotated[bool, typer.Option("--batch", help="with --executor ray: one Ray task per batch of vehicles")] = (
        False
    ),
    gpus_per_task: Annotated[float | None, typer.Option(help="with --executor ray: GPUs per Ray task, e.g. 1")] = None,
    max_vehicles: Annotated[int | None, typer.Option(help="most vehicles a batch (default 1024)")] = None,
    out_dir: Annotated[Path | None, typer.Option("--out", help="suite folder (default reports/suites/<time>)")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="go on with --out, skipping its finished runs")] = False,
    device: Annotated[str, typer.Option(help="cpu or cuda:0 (for the Warp controllers)")] = "cpu",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress output")] = False,
    junit: Annotated[Path | None, typer.Option(help="also write JUnit XML here (one case a run)")] = None,
) -> None:
    """Fly the matrix PATH x controllers x plants x seeds x sweeps; write results.jsonl, tables and a report."""
    from harness.junit import check_junit_path, suite_cases, write_junit
    from harness.provenance import provenance
    from harness.suite.commands import prepare
    from harness.suite.matrix import SuiteInputError
    from harness.suite.suite import run_suite

    try:
        prep = prepare(list(paths or []), controllers, plants, seeds, seed_list, sweep, duration, jobs, executor,
                       ray_address, out_dir, resume, device, batch, gpus_per_task, max_vehicles)  # fmt: skip
    except SuiteInputError as e:
        _fail_input(e.messages)
    if check_junit_path(junit):
        _fail_input([check_junit_path(junit)])
    _warn(list(dict.fromkeys(w for s in prep.specs for w in s.loaded.warnings)))
    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
        TimeRemainingColumn(), console=console, disable=quiet or not console.is_terminal,
    )  # fmt: skip
    plain = not quiet and not console.is_terminal

    def on_progress(p: Any) -> None:
        bar.update(task, completed=p.done, description=f"failed {p.failed}")
        if plain:
            eta = "-" if p.eta_s is None else str(_dt.timedelta(seconds=round(p.eta_s)))
            console.print(f"[{p.done}/{p.total}] {_run_line(p.record)} (failed {p.failed}, ETA {eta})",
                          highlight=False, markup=False, soft_wrap=True)  # fmt: skip

    with bar:
        task = bar.add_task("failed 0", total=len(prep.specs))
        oc = run_suite(prep.specs, prep.out_dir, prep.executor, resume=resume, device=device,
                       provenance=provenance(sys.argv), on_progress=on_progress, arguments=prep.arguments)  # fmt: skip
    if oc.skipped:
        out.print(f"resumed: {oc.skipped} of {oc.total} runs were already finished", highlight=False)
    out.print(f"{oc.ran} runs flown, {oc.failed} did not pass ({oc.errors} raised), {oc.wall_s:.1f} s", highlight=False)
    for line in oc.verdict_lines():
        out.print(line, highlight=False, markup=False, soft_wrap=True)
    out.print(f"wrote {prep.out_dir}/ (results.jsonl, table.md, table.csv, report.md, report.html)", highlight=False)
    if junit is not None:
        problem = write_junit(junit, "sampi suite", suite_cases(oc.records), oc.wall_s)
        if problem:
            console.print(f"[yellow]warning:[/] could not write {problem}", highlight=False, soft_wrap=True)
    if oc.stopped:
        console.print(f"{oc.stopped}: {oc.skipped + oc.ran} of {oc.total} runs finished; --resume flies the rest",
                      highlight=False)  # fmt: skip
        _exit_now(EXIT_INTERRUPTED if oc.stopped == "interrupted" else EXIT_TERMINATED)
    raise typer.Exit(EXIT_PASS if oc.passed else EXIT_FAIL)


def _run_line(rec: dict[str, Any]) -> str:
    """A suite's line for one finished run: its verdict, id, MAE and wall time."""
    mae = rec.get("mae_m")
    wall = (rec.get("timing") or {}).get("wall_s")
    return (f"{rec.get('verdict') or rec.get('status')} {rec['run_id']}: MAE "
            + ("-" if mae is None else f"{mae:.4f} m") + ("" if wall is None else f", {wall:.1f} s"))


@app.command()
def gate(
    baseline: Annotated[Path | None, typer.Option(help="baseline file (default fixtures/baselines/ci.json)")] = None,
    junit: Annotated[Path | None, typer.Option(help="also write the JUnit XML here")] = None,
    update_baseline: Annotated[bool, typer.Option("--update-baseline", help="rewrite the baseline's numbers")] = False,
    out_dir: Annotated[Path | None, typer.Option("--out", help="gate folder (default reports/gate/<time>)")] = None,
    jobs: Annotated[int, typer.Option(help="worker processes")] = 2,
) -> None:
    """Fly the CI subset and compare each metric with the baseline (one-sided); exit 1 on a regression."""
    from harness.provenance import provenance
    from harness.suite import gate as g
    from harness.suite.matrix import SuiteInputError

    try:
        path, base, specs, out_path = g.prepare_gate(baseline, out_dir, jobs)
    except SuiteInputError as e:
        _fail_input(e.messages)
    _check_out_file(junit, "--junit")
    console.print(f"gate: {len(specs)} runs from {path}", highlight=False)
    oc = g.run_gate(path, base, specs, out_path, jobs, update_baseline, provenance(sys.argv))
    rows = [[f"[red]{c}[/]" if c == "REGRESSION" else c for c in row] for row in g.table_rows(oc.rows)]
    print_table(f"gate against {path}", g.COLUMNS, rows)
    if junit is not None:
        junit.parent.mkdir(parents=True, exist_ok=True)
        junit.write_bytes(oc.junit)
    out.print(f"wrote {out_path}/ (gate.md, junit.xml, results.jsonl); {oc.wall_s:.1f} s", highlight=False)
    if oc.stopped:
        _exit_now(EXIT_INTERRUPTED if oc.stopped == "interrupted" else EXIT_TERMINATED)
    if update_baseline:
        if oc.update_refused:
            console.print(f"[red]error:[/] --update-baseline: {oc.update_refused}", highlight=False)
            raise typer.Exit(EXIT_FAIL)
        out.print(f"updated {path}: " + (f"{len(oc.changes)} values changed" if oc.changes else "nothing changed"),
                  highlight=False)  # fmt: skip
        for line in oc.changes:
            out.print(f"  {line}", highlight=False)
        raise typer.Exit(EXIT_PASS)
    bad = sum(r.regressed for r in oc.rows)
    out.print(f"gate: {'FAIL' if bad else 'PASS'} ({bad} regressions of {len(oc.rows)} metrics)", highlight=False)
    raise typer.Exit(EXIT_FAIL if bad else EXIT_PASS)


@app.command()
def compare(
    run_a: Annotated[Path, typer.Argument(help="run folder (summary.json), suite folder (results.jsonl) or ULog")],
    run_b: Annotated[Path, typer.Argument(help="the same kind of folder (or a ULog), judged against RUN_A")],
    tolerance: Annotated[float, typer.Option(help="relative tolerance on MAE and RMSE")] = 0.05,
    tolerance_abs: Annotated[float, typer.Option(help="absolute tolerance on MAE and RMSE, m")] = 0.002,
    out_dir: Annotated[Path | None, typer.Option("--out", help="plots folder (default reports/compare/<time>)")] = None,
) -> None:
    """Metrics of RUN_A and RUN_B side by side, overlaid plots; exit 1 when B is worse beyond the tolerance."""
    from harness.suite import compare as c
    from harness.suite.commands import default_out
    from harness.suite.matrix import SuiteInputError
    from harness.suite.suite import check_out_dir

    try:
        if tolerance < 0 or tolerance_abs < 0:
            raise SuiteInputError(["--tolerance, --tolerance-abs: must be >= 0"])
        target = out_dir or default_out("reports/compare")
        check_out_dir(target, resume=False)
        a, b = c.load_sides(run_a, run_b, target)  # a ULog on either side is judged into target/log_a, log_b
        result = c.compare(a, b, tolerance_abs, tolerance)
    except SuiteInputError as e:
        _fail_input(e.messages)
    plots = c.write(target, a, b, result)
    if result.note:
        console.print(f"[yellow]warning:[/] {result.note}", highlight=False, soft_wrap=True)
    print_table(f"A {run_a}  vs  B {run_b}", c.COLUMNS,
                [[f"[red]{x}[/]" if x == "WORSE" else x for x in row] for row in c.table_rows(result)])  # fmt: skip
    for side, keys in (("A", result.only_a), ("B", result.only_b)):
        if keys:
            out.print(f"only in {side} (not compared): {', '.join(keys)}", highlight=False)
    out.print(f"wrote {target}/ (compare.md, compare.json, {len(plots)} overlay plots)", highlight=False)
    out.print(f"verdict: {'B is WORSE than A' if result.worse else 'B is not worse than A'}", highlight=False)
    raise typer.Exit(EXIT_FAIL if result.worse else EXIT_PASS)


def _positive(value: float) -> float:
    if not value > 0:
        raise typer.BadParameter(f"must be > 0 (got {value:g})")
    return value


def _log_fail(e: Exception) -> None:
    from rich.markup import escape  # the messages hold brackets: '.[logs]', q[0], control[3]

    _fail_input([escape(line) for line in str(e).splitlines()])


@app.command("log")
def log_cmd(
    log: Annotated[Path, typer.Argument(help="PX4 log (.ulg or .ulg.xz) or a sampi run folder")],
    scenario: Annotated[Path | None, typer.Option(help="judge against this scenario's trajectory")] = None,
    out_dir: Annotated[Path | None, typer.Option("--out", help="output folder (default reports/logs/<log>-<time>)")] = (
        None
    ),
    vehicle: Annotated[str | None, typer.Option(help="the thrust map for newtons (default: the scenario's)")] = None,
    segment: Annotated[str, typer.Option(help="auto, offboard, offboard:N, armed, all or T0:T1 (log seconds)")] = (
        "auto"
    ),
    align: Annotated[str, typer.Option(help="with --scenario: its t = 0 at the OFFBOARD start, or a log time (s)")] = (
        "offboard"
    ),
    ref_offset: Annotated[float, typer.Option(help="with --scenario: seconds after --align where its t = 0 is")] = 0.0,
    ref_speed: Annotated[float, typer.Option(help="with --scenario: its time runs at this times the log's")] = 1.0,
    rate: Annotated[float | None, typer.Option(help="the grid's rate, Hz (default: the command rate)")] = None,
    state: Annotated[str, typer.Option(help="auto (the ground truth where there is one), truth or estimate")] = "auto",
    force: Annotated[bool, typer.Option("--force", help="overwrite a non-empty --out folder")] = False,
) -> None:
    """Judge a real flight (a PX4 ULog) as `sampi run` judges a simulated one: the same metrics,
    gates and records. Exit 0 passed, 1 failed or did not complete, 2 invalid input."""
    from harness.logs import LogError
    from harness.logs.commands import log_command

    if out_dir is None:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = Path("reports/logs") / f"{log.name.split('.')[0]}-{stamp}"
    _check_out_dir(out_dir, force)
    try:
        o = log_command(log, out_dir, scenario, vehicle, segment, align, ref_offset, ref_speed, rate, state)
    except LogError as e:
        _log_fail(e)
    for p in o.problems:
        console.print(f"[yellow]warning:[/] could not write {p}", highlight=False, soft_wrap=True)
    s = o.summary
    rows = [[g.name, f"{g.value:.4f}" if isinstance(g.value, float) else str(g.value), str(g.limit),
             ("[green]pass[/]" if g.passed else "[red]FAIL[/]") + (f" ({g.note})" if g.note else "")]
            for g in o.verdict.gates]  # fmt: skip
    print_table(f"{s['scenario']} (log): {o.verdict.word}", ("gate", "value", "limit", "result"), rows)
    for note in s.get("notes", []):
        out.print(f"- {note}", highlight=False, markup=False, soft_wrap=True)
    out.print(f"{s['exit_message']}; MAE {o.metrics.mae_m:.4f} m, RMSE {o.metrics.rmse_m:.4f} m over "
              f"{s['log']['rows_judged']} rows", highlight=False)  # fmt: skip
    out.print(f"verdict: {o.verdict.word}", highlight=False)
    out.print(f"wrote {out_dir}/", highlight=False)
    raise typer.Exit(o.verdict.exit_code)


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="PX4 log (.ulg or .ulg.xz) or a sampi run folder")],
    plant: Annotated[list[str] | None, typer.Option(help="plant to replay through (repeatable; default px4_like)")] = (
        None
    ),
    vehicle: Annotated[list[str] | None, typer.Option(help="vehicle file or name (repeatable)")] = None,
    segment: Annotated[str, typer.Option(help="auto, offboard, offboard:N, armed, all or T0:T1 (log seconds)")] = (
        "auto"
    ),
    state: Annotated[str, typer.Option(help="auto (the ground truth where there is one), truth or estimate")] = "auto",
    out_dir: Annotated[Path | None, typer.Option("--out", help="output folder (default reports/replay/<log>-<t>)")] = (
        None
    ),
) -> None:
    """The logged rate and thrust setpoints through each plant's rate loop, open loop, in 0.5 s and
    1 s windows: each plant's prediction error beside a constant-velocity extrapolation."""
    from harness.logs import LogError
    from harness.logs.commands import replay_command
    from harness.logs.replay import COLUMNS

    if out_dir is None:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = Path("reports/replay") / f"{log.name.split('.')[0]}-{stamp}"
    _check_out_dir(out_dir, True)
    try:
        o = replay_command(log, list(plant or ["px4_like"]), list(vehicle or []), out_dir, segment, state)
    except LogError as e:
        _log_fail(e)
    print_table(f"replay of {log}: {o.segment}", COLUMNS, [[f"[red]{x}[/]" if x == "NO" else x for x in r]
                                                          for r in o.rows])  # fmt: skip
    for note in o.notes:
        out.print(f"- {note}", highlight=False, markup=False, soft_wrap=True)
    out.print(f"wrote {out_dir}/ ({', '.join(o.files)})", highlight=False)


@app.command("fit-vehicle")
def fit_vehicle(
    src: Annotated[Path, typer.Argument(help="PX4 log (.ulg or .ulg.xz) or a sampi run folder")],
    out_file: Annotated[
        Path | None, typer.Option("--out", help="vehicle file (default reports/fits/<log>_fit.yaml)")
    ] = None,
    vehicle: Annotated[str | None, typer.Option(help="what is known: a vehicle file or name (its thrust map)")] = None,
    assume: Annotated[str, typer.Option(help="with --vehicle: thrust_map (fit the mass) or mass (fit the map)")] = (
        "thrust_map"
    ),
    segment: Annotated[str, typer.Option(help="auto, offboard, offboard:N, armed, all or T0:T1 (log seconds)")] = (
        "auto"
    ),
    state: Annotated[str, typer.Option(help="auto (the ground truth where there is one), truth or estimate")] = "auto",
    name: Annotated[str | None, typer.Option(help="the fitted vehicle's name (default <base>_fit)")] = None,
) -> None:
    """Identify the vehicle by least squares (hover thrust, mass or thrust map scale, drag, motor
    and rate-loop time constants), write a vehicle file, check it on a held-out segment."""
    from harness.logs import LogError
    from harness.logs.commands import fit_command

    target = out_file or Path("reports/fits") / f"{src.name.split('.')[0] or 'run'}_fit.yaml"
    try:
        o = fit_command(src, target, vehicle, assume, segment, state, name)
    except LogError as e:
        _log_fail(e)
    r = o.result
    print_table(f"fit of {src}: {r.segment.label}, fit {r.fit_span_s[0]:.2f}-{r.fit_span_s[1]:.2f} s",
                ("quantity", "value"), o.rows)  # fmt: skip
    c = r.check
    if c.get("windows"):
        word = "better" if c["better"] else "[red]NOT better[/]"
        out.print(f"held-out check ({c['plant']}, {c['windows']} windows of {c['window_s']:g} s, log time "
                  f"{r.held_out_s[0]:.2f}-{r.held_out_s[1]:.2f} s): median position error "
                  f"{c['before_pos_err_m_median']:.4g} m with {r.base.name}, {c['after_pos_err_m_median']:.4g} m "
                  f"fitted: {word}" + ("" if c["better"] else f" ({c['why_not']})"), soft_wrap=True)  # fmt: skip
    else:
        out.print(f"held-out check: not run ({c.get('error')})", highlight=False, markup=False, soft_wrap=True)
    for note in r.notes:
        out.print(f"- {note}", highlight=False, markup=False, soft_wrap=True)
    out.print(f"wrote {o.out}", highlight=False)


@app.command("export")
def export_cmd(
    run_dir: Annotated[Path, typer.Argument(help="a sampi run folder (trajectory.csv, summary.json)")],
    out_file: Annotated[Path | None, typer.Option("--out", help="the ULog (default RUN_DIR/run.ulg)")] = None,
    vehicle: Annotated[str | None, typer.Option(help="thrust map to normalize with (default: the run's)")] = None,
) -> None:
    """A sampi run as a PX4 ULog (PX4's topic names), for ulog_info, Flight Review, PlotJuggler."""
    from harness.logs import LogError
    from harness.logs.commands import export_command

    try:
        e = export_command(run_dir, out_file or run_dir / "run.ulg", vehicle)
    except LogError as err:
        _log_fail(err)
    out.print(f"wrote {e.path}: {e.rows} rows of {', '.join(e.topics)}", highlight=False, soft_wrap=True)
    for topic, why in e.left_out.items():
        out.print(f"- no {topic}: {why}", highlight=False, markup=False, soft_wrap=True)


@app.command("sim-vehicle")
def sim_vehicle(
    connect: Annotated[str, typer.Option(help="where the client listens (PX4 SITL's addressing)")] = (
        "udpin://127.0.0.1:14540"
    ),
    lockstep: Annotated[bool, typer.Option("--lockstep/--realtime", help="paced by setpoints, or the wall clock")] = (
        False
    ),
    scenario: Annotated[Path | None, typer.Option(help="its plant, vehicle and disturbances")] = None,
    vehicle: Annotated[str | None, typer.Option(help="the plant's vehicle file or name (e.g. px4_sih)")] = None,
    fault: Annotated[str | None, typer.Option(help="inject a fault (for sampi preflight)")] = None,
    duration: Annotated[float | None, typer.Option(help="stop after this many wall seconds")] = None,
    stats: Annotated[Path | None, typer.Option(help="write the counters and events as JSON at the end")] = None,
    mocap_out: Annotated[str | None, typer.Option(help="send a simulated mocap stream to udpout://HOST:PORT")] = None,
    mocap_rate: Annotated[float, typer.Option(help="mocap rate, Hz (> 0)", callback=_positive)] = 200.0,
    mocap_latency: Annotated[float, typer.Option(min=0.0, help="mocap latency, s")] = 0.0,
    mocap_dropout: Annotated[float, typer.Option(min=0.0, max=1.0, help="mocap dropout probability, 0-1")] = 0.0,
) -> None:
    """Serve our plant as a PX4 over MAVLink 2 (a stand-in for PX4 SITL + SIH)."""
    from harness.mavlink.sim_vehicle import serve_command

    _check_out_file(stats, "--stats")
    code, lines = serve_command(connect, lockstep, scenario, vehicle, fault, duration, stats, mocap_out,
                                mocap_rate, mocap_latency, mocap_dropout,
                                echo=lambda line: out.print(line, highlight=False, soft_wrap=True))  # fmt: skip
    for line in lines:
        if isinstance(line, TextTable):
            show_table(line)
        else:
            (console if code else out).print(line, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


@app.command()
def preflight(
    connect: Annotated[str, typer.Option(help="the vehicle's MAVSDK URL")] = "udpin://127.0.0.1:14540",
    scenario: Annotated[Path | None, typer.Option(help="the scenario to fly (controller, trajectory, rates)")] = None,
    vehicle: Annotated[str | None, typer.Option(help="vehicle file or name (default: the scenario's, else table1)")] = (
        None
    ),
    json_file: Annotated[Path | None, typer.Option("--json", help="write the record as JSON here")] = None,
    md_file: Annotated[Path | None, typer.Option("--md", help="write the record as Markdown here")] = None,
    limits: Annotated[Path | None, typer.Option(help="thresholds (YAML of PreflightLimits fields)")] = None,
    device: Annotated[str, typer.Option(help="the controller's device for the deadline check")] = "cpu",
    mocap: Annotated[str | None, typer.Option(help="mocap stream, udpin://HOST:PORT (checked and forwarded)")] = None,
    window: Annotated[float | None, typer.Option(help="measuring window, s (default 2)")] = None,
    junit: Annotated[Path | None, typer.Option(help="also write JUnit XML here (one case a check)")] = None,
) -> None:
    """The checklist before a flight: link, vehicle state, battery, streams, PX4 parameters, this
    machine. Exit 0 all passed (warnings allowed), 1 a check failed, 2 invalid input."""
    from harness.preflight import preflight_command

    _check_out_file(json_file, "--json")
    _check_out_file(md_file, "--md")
    code, title, columns, rows, lines = preflight_command(connect, scenario, vehicle, json_file, md_file, limits,
                                                          device, mocap, window, junit_path=junit)  # fmt: skip
    if code == EXIT_INVALID:
        _fail_input([line.removeprefix("error: ") for line in lines])
    colour = {"FAIL": "[red]FAIL[/]", "WARN": "[yellow]WARN[/]", "pass": "[green]pass[/]"}
    print_table(title, columns, [[r[0], colour.get(r[1], r[1]), *r[2:]] for r in rows])
    for line in lines:
        out.print(line, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


if __name__ == "__main__":
    app()
