"""What the CLI prints reads in an 80-column terminal and in a CI log: the help of every command
keeps every option name whole (no `--realtime-guida…`), shows no `<bool>` beside a flag, and lists
each command's first sentence whole, without cuts or stray line breaks."""

from __future__ import annotations

import re
from typing import Any

import typer
from typer.testing import CliRunner

from cli import app

runner = CliRunner()


def _commands(group: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    out = [(path, group)]
    for name, cmd in getattr(group, "commands", {}).items():
        out += _commands(cmd, (*path, name))
    return out


def _help(path: tuple[str, ...]) -> str:
    result = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    return result.output


def test_every_help_keeps_option_names_whole_at_80_columns() -> None:
    commands = _commands(typer.main.get_command(app))
    assert len(commands) > 10  # the root, its commands and bench's
    for path, cmd in commands:
        text = _help(path)
        tokens = set(re.split(r"[\s,/\[\]]+", text))
        for param in cmd.params:
            for name in [*param.opts, *param.secondary_opts]:
                if name.startswith("-"):
                    assert name in tokens, (path, name, text)
        assert "…" not in text and "<bool>" not in text, (path, text)
        assert max(len(line) for line in text.splitlines()) <= 80, (path, text)
        assert not re.search(r"\w-\n", text), (path, text)  # no word broken at its hyphen


def test_the_command_list_has_each_first_sentence_whole() -> None:
    for path, group in _commands(typer.main.get_command(app)):
        if not hasattr(group, "commands"):
            continue
        text = " ".join(_help(path).split())
        for cmd in group.commands.values():
            first = " ".join((cmd.help or "").split())
            first = first[: first.index(". ") + 1] if ". " in first else first
            assert first in text, (path, first, text)
        assert "..." not in text.split("Commands:")[1], (path, text)


PREFLIGHT_LIKE = [
    ["controller_deadline", "FAIL", "px4_pid on cpu: p99 12.06 ms, median 0.28 ms, max 18.50 ms",
     "p99 <= 5 ms (0.5 of 10 ms)", "the controller is too slow on this machine: use the GPU (--device cuda:0), a "
     "smaller K / L, realtime guidance (its own process), or a quieter machine (close other programs)"],
    ["hover_px4_pid_px4_like_seed0", "pass", "0 % (0 lost of 509)", "<= 1 % (fail > 5 %)", "-"],
]  # fmt: skip
COLUMNS5 = ("check", "result", "measured", "limit", "what to do")


def test_a_plain_table_wraps_long_cells_inside_their_column() -> None:
    from harness.texttable import GAP, TextTable, column_widths, plain_lines

    for width in (80, 100, 120):
        lines = plain_lines(TextTable("preflight", COLUMNS5, PREFLIGHT_LIKE), width)
        assert max(len(line) for line in lines) <= width, (width, lines)
        widths = column_widths(COLUMNS5, PREFLIGHT_LIKE, width)
        starts = [sum(widths[:i]) + len(GAP) * i for i in range(len(widths))]
        for j, (a, n) in enumerate(zip(starts, widths, strict=True)):  # each column's text stays in its column
            got = " ".join(line[a : a + n].strip() for line in lines[2:] if line[a : a + n].strip())
            assert got == " ".join(" ".join(r[j].split()) for r in PREFLIGHT_LIKE), (width, j, lines)
    narrow = plain_lines(TextTable("preflight", COLUMNS5, PREFLIGHT_LIKE), 40)  # too narrow for the words
    assert "controller_deadline" in narrow[2] and "hover_px4_pid_px4_like_seed0" in " ".join(narrow)


def test_a_table_never_cuts_a_run_id_or_a_metric_name() -> None:
    from rich.console import Console

    import cli

    rows = [["hover_px4_pid_px4_like_seed0", "motor_smoothness_n", "0.0012", "+10 % or 0.002", "[red]REGRESSION[/]"]]
    columns = ("run", "metric", "now", "tolerance", "verdict")
    saved = cli.out
    try:
        for width in (80, 120):
            cli.out = Console(force_terminal=True, width=width, color_system=None, record=True)
            cli.print_table("gate", columns, rows)
            text = cli.out.export_text()
            assert "…" not in text and "hover_px4_pid_px4_like_seed0" in text and "motor_smoothness_n" in text, text
        cli.out = Console(force_terminal=False, width=200, record=True)
        cli.print_table("gate", columns, rows)
        assert "hover_px4_pid_px4_like_seed0  motor_smoothness_n" in cli.out.export_text()
    finally:
        cli.out = saved
