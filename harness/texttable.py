"""Tables as plain text lines, for a CI log (or any output that is not a terminal): a title, the
header, the rows, each column as wide as its cells or, when the table would pass `width`, with
its long cells wrapped at spaces inside their own column. A word (a run id, a metric name, an
option, a number) is never cut: the columns shrink only down to their longest word, and a table
whose words alone pass `width` is printed wider than it."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field

GAP = "  "  # between columns
DEFAULT_WIDTH = 120  # a CI log's page when nothing says otherwise (COLUMNS)


@dataclass(frozen=True)
class TextTable:
    """What a command prints as a table: the cli draws it with rich on a terminal, as
    plain_lines() elsewhere."""

    title: str
    columns: tuple[str, ...]
    rows: list[list[str]] = field(default_factory=list)


def _longest_word(text: str) -> int:
    return max((len(w) for w in text.split()), default=0)


def column_widths(columns: tuple[str, ...], rows: list[list[str]], width: int) -> list[int]:
    """Each column's width: its widest cell, then, while the table passes `width`, the widest
    column that can give a character without cutting a word (or its header) gives one."""
    widths = [max([len(c), *(len(r[i]) for r in rows)]) for i, c in enumerate(columns)]
    floor = [max([len(c), *(_longest_word(r[i]) for r in rows)]) for i, c in enumerate(columns)]
    excess = sum(widths) + len(GAP) * (len(columns) - 1) - width
    while excess > 0:
        give = [i for i in range(len(widths)) if widths[i] > floor[i]]
        if not give:
            break
        i = max(give, key=lambda j: widths[j])
        widths[i] -= 1
        excess -= 1
    return widths


def plain_lines(table: TextTable, width: int = DEFAULT_WIDTH) -> list[str]:
    """The table as lines of at most `width` characters (wider only where one word is)."""
    rows = [[str(c) for c in r] for r in table.rows]
    widths = column_widths(table.columns, rows, width)
    lines = [table.title] if table.title else []
    for cells in [list(table.columns), *rows]:
        wrapped = [
            textwrap.wrap(c, w, break_long_words=False, break_on_hyphens=False) or [""]
            for c, w in zip(cells, widths, strict=True)
        ]
        for k in range(max(len(w) for w in wrapped)):
            parts = [(w[k] if k < len(w) else "").ljust(n) for w, n in zip(wrapped, widths, strict=True)]
            lines.append(GAP.join(parts).rstrip())
    return lines
