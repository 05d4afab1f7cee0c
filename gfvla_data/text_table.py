"""Tables as text: aligned columns for the console, or Markdown (the dataset card). Cells are strings the
caller has already formatted; this module only lays them out."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Column:
    title: str
    align: Literal["<", ">"] = "<"  # aligned text only
    width: int = 0  # aligned text only: at least this wide; a wider cell widens the column
    gap: int = 2  # aligned text only: spaces before the column (none before the first)


def render_table(
    columns: Sequence[Column | str],
    rows: Sequence[Sequence[str]],
    *,
    style: Literal["text", "markdown"] = "text",
    rule: Literal["columns", "line"] = "columns",
    trim: bool = False,
) -> list[str]:
    """The table's lines: header, rule, then one line per row (a short row leaves its last columns empty).

    `style="markdown"`: `| a | b |` lines under a `|---|---|` rule (no padding). `style="text"`: every column
    padded to its width; `rule="columns"` draws dashes under each column, `rule="line"` one line as long as
    the header; `trim` drops trailing spaces (a last column left unpadded)."""
    cols = [c if isinstance(c, Column) else Column(c) for c in columns]
    full = [list(r) + [""] * (len(cols) - len(r)) for r in rows]
    if style == "markdown":
        return [
            "| " + " | ".join(c.title for c in cols) + " |",
            "|" + "---|" * len(cols),
            *("| " + " | ".join(r) + " |" for r in full),
        ]
    widths = [max(c.width, len(c.title), *(len(r[i]) for r in full)) for i, c in enumerate(cols)]

    def line(cells: Sequence[str]) -> str:
        text = "".join(
            (" " * c.gap if i else "") + (cell.rjust(w) if c.align == ">" else cell.ljust(w))
            for i, (c, w, cell) in enumerate(zip(cols, widths, cells))
        )
        return text.rstrip() if trim else text

    head = line([c.title for c in cols])
    if rule == "line":
        sep = "-" * len(head)
    else:
        sep = "".join((" " * c.gap if i else "") + "-" * w for i, (c, w) in enumerate(zip(cols, widths)))
    return [head, sep, *(line(r) for r in full)]
