"""What a conversion prints at the end: the skipped sources and why, then one summary table.

The same content is written as JSON (`<out>.report.json`, schema `gfvla.convert_report/1`: dataset, repo_id,
kind, sources, episodes, frames, skipped [{index, source, stage, error}], low_detection, stamp_order). The last
lines (standard error) are warnings: entities found on too few frames, stamps put back in order and, when any
source was skipped, how many: a skipped source is data the dataset lacks, so it must not pass unseen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from gfvla_data.text_table import render_table

REPORT_FORMAT = "gfvla.convert_report/1"


@dataclass
class RunSummary:
    out: Path
    sources: int
    episodes: int
    frames: int
    skipped: list[dict]
    seconds: float
    converted_now: int
    report_path: Path | None
    low_detection: list[dict] = field(default_factory=list)  # detection_report.low_detection rows
    stamp_order: list[dict] = field(default_factory=list)  # stamp_report.stamp_order_rows rows

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def build_report(spec) -> dict:
    """The report of a run (a `run_spec.RunSpec`) from its complete chunks' manifests and its pre-scan skips."""
    from gfvla_conversion.run.chunk_manifest import complete_chunks, manifests, skipped
    from gfvla_conversion.run.detection_report import low_detection
    from gfvla_conversion.run.stamp_report import stamp_order_rows

    ms = manifests(spec)
    converted = [c for m in ms.values() for c in m.converted]
    return {
        "schema": REPORT_FORMAT,
        "dataset": spec.out,
        "repo_id": spec.repo_id,
        "kind": spec.kind,
        "sources": len(spec.sources),
        "episodes": sum(m.episodes for m in ms.values()),
        "frames": sum(m.frames for m in ms.values()),
        "chunks": len(complete_chunks(spec)),
        "skipped": skipped(spec),
        "low_detection": low_detection(converted),
        "stamp_order": stamp_order_rows(converted),
    }


def _short(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def _short_path(text: str, width: int) -> str:
    """A long path cut at its start: the file name, what a user looks for, stays."""
    return text if len(text) <= width else "…" + text[-(width - 1) :]


def _without_source(error: str, source: str) -> str:
    """The reason without its leading `<source>: ` (the table shows the source beside it)."""
    return error[len(source) + 2 :] if error.startswith(source + ": ") else error


def skipped_table(skipped: list[dict], width: int = 100) -> str:
    """One row per skipped source: index, source, stage (scan | convert), the one-line reason."""
    rows = [
        [
            str(d["index"]),
            _short_path(str(d["source"]), 48),
            d.get("stage", ""),
            _short(_without_source(str(d["error"]), str(d["source"])), width),
        ]
        for d in skipped
    ]
    return "\n".join(render_table(["#", "source", "stage", "reason"], rows))


def summary_table(
    *,
    out: Path | str,
    sources: int,
    episodes: int,
    frames: int,
    skipped: int,
    seconds: float,
    resumed: int = 0,
    report: Path | str | None = None,
    low_detection: int = 0,
    stamps_reordered: int = 0,
) -> str:
    fps = frames / seconds if seconds > 0 else 0.0
    rows = [
        ["dataset", str(out)],
        ["sources", str(sources)],
        ["episodes", str(episodes)],
        ["frames", str(frames)],
        ["skipped", str(skipped)],
        ["time", f"{seconds:.1f} s"],
        ["throughput", f"{fps:.1f} frames/s"],
    ]
    if resumed:
        rows.insert(5, ["kept from earlier run", str(resumed)])
    if low_detection:
        rows.insert(5, ["low detection", f"{low_detection} entity-episode(s) (warnings below)"])
    if stamps_reordered:
        rows.insert(5, ["stamps reordered", f"{stamps_reordered} episode(s) (warning below)"])
    if report:
        rows.append(["report", str(report)])
    return "\n".join(render_table(["", ""], rows))


def print_run(summary, file=None) -> None:
    """Print the skip table (if any) and the summary table of a `RunSummary`."""
    import sys

    file = file or sys.stdout
    if summary.skipped:
        print(f"\n{len(summary.skipped)} source(s) skipped:", file=file)
        print(skipped_table(summary.skipped), file=file)
    print("", file=file)
    print(
        summary_table(
            out=summary.out,
            sources=summary.sources,
            episodes=summary.episodes,
            frames=summary.frames,
            skipped=len(summary.skipped),
            seconds=summary.seconds,
            resumed=max(0, summary.episodes - summary.converted_now) if summary.converted_now else 0,
            report=summary.report_path,
            low_detection=len(getattr(summary, "low_detection", [])),
            stamps_reordered=len({r["index"] for r in getattr(summary, "stamp_order", [])}),
        ),
        file=file,
    )
    from gfvla_conversion.run import detection_report, stamp_report

    for line in detection_report.warning_lines(getattr(summary, "low_detection", [])):
        print(line, file=sys.stderr)
    for line in stamp_report.warning_lines(getattr(summary, "stamp_order", []), summary.episodes):
        print(line, file=sys.stderr)
    if summary.skipped:
        print(skipped_warning(len(summary.skipped), summary.sources, summary.report_path), file=sys.stderr)


def skipped_warning(skipped: int, sources: int, report: Path | str | None) -> str:
    where = f"the table above and {report}" if report else "the table above"
    return (
        f"warning: {skipped} of {sources} source(s) skipped ({100 * skipped / max(sources, 1):.1f} %): their "
        f"episodes are not in the dataset; {where} say why: fix them and convert again "
        "(--on-error fail stops at the first)"
    )
