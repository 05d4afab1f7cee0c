"""`render_table`: aligned text for the console and Markdown for the card, from cells the caller formatted."""

from __future__ import annotations

from gfvla_data.text_table import Column, render_table


def test_aligned_text_widens_columns_to_their_cells():
    lines = render_table(["#", "source"], [["0", "a.mcap"], ["12", "b"]])
    assert lines == ["#   source", "--  ------", "0   a.mcap", "12  b     "]


def test_fixed_widths_right_alignment_one_rule_and_trimmed_short_rows():
    cols = [Column("ep", ">", 4, gap=0), Column("rate", ">", 6, gap=1), Column("name")]
    lines = render_table(cols, [["0", "99.0%", "demo_a"], ["mean", "50.0%"]], rule="line", trim=True)
    assert lines == ["  ep   rate  name", "-----------------", "   0  99.0%  demo_a", "mean  50.0%"]


def test_markdown():
    assert render_table(["a", "b"], [["1", "`x`"]], style="markdown") == [
        "| a | b |",
        "|---|---|",
        "| 1 | `x` |",
    ]
    assert render_table(["a"], [], style="markdown") == ["| a |", "|---|"]
