"""Trials whose header stamps were put back in order: one row per episode and topic, one warning line per run.

Stamps that step back within `--stamp-tolerance` (driver jitter) are reordered, not refused (`readers.stamps`);
the run says how often and how far, in the console after the summary and as `stamp_order` in
`<out>.report.json`, so that a user sees how far their clocks disagree with the log order.
"""

from __future__ import annotations


def stamp_order_rows(converted: list[dict]) -> list[dict]:
    """[{index, source, topic, reordered, largest_step_back_s, duplicates_dropped}] for every converted source
    whose streams were put in stamp order, by source then topic (`converted`: the manifests' entries)."""
    out = []
    for c in sorted(converted, key=lambda d: d["index"]):
        for topic, o in sorted((c.get("stamp_order") or {}).items()):
            out.append(
                {
                    "index": c["index"],
                    "source": c["source"],
                    "topic": topic,
                    "reordered": int(o["reordered"]),
                    "largest_step_back_s": float(o["largest_step_back_s"]),
                    "duplicates_dropped": int(o["duplicates_dropped"]),
                }
            )
    return out


def warning_lines(rows: list[dict], episodes: int) -> list[str]:
    """One line for the run (none when no stream was reordered)."""
    if not rows:
        return []
    sources = len({r["index"] for r in rows})
    reordered = sum(r["reordered"] for r in rows)
    duplicates = sum(r["duplicates_dropped"] for r in rows)
    worst = max(rows, key=lambda r: r["largest_step_back_s"])
    dup = f", {duplicates} message(s) with a repeated stamp dropped" if duplicates else ""
    return [
        f"warning: header stamps out of log order in {sources} of {episodes} episode(s): {reordered} "
        f"message(s) put back in stamp order{dup}, at most {1e3 * worst['largest_step_back_s']:.3f} ms back "
        f"({worst['topic']} in {worst['source']}); within --stamp-tolerance, so converted; the report's "
        "stamp_order lists every stream"
    ]
