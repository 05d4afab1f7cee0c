"""Finishing a run: one complete chunk is the dataset; several are aggregated (LeRobot `aggregate_datasets`)
and the gfvla parts the aggregation does not carry are re-applied. Then validation, the report, the rename to
`<out>` and the removal of `<out>.partial`."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

from gfvla_conversion.common import atomic_json
from gfvla_conversion.common import schema as S
from gfvla_conversion.run.chunk_manifest import complete_chunks, skipped
from gfvla_conversion.run.report import build_report
from gfvla_conversion.run.run_spec import RunSpec
from gfvla_conversion.write.encoding import native_log_level
from gfvla_data.errors import GfvlaError
from gfvla_dataset import DatasetFiles


def aggregate(spec: RunSpec, chunks: list[int]) -> Path:
    """`aggregate_datasets` of the given complete chunks, in order, into `<out>.partial/final`; then the gfvla
    parts LeRobot's aggregation does not carry (checked, and re-applied from the chunks if lost)."""
    from lerobot.datasets.aggregate import aggregate_datasets

    final = spec.final
    if final.exists():  # killed during an earlier aggregation
        shutil.rmtree(final)
    roots = [spec.chunk_dir(c) for c in chunks]
    with _without_progress_bars():
        aggregate_datasets([f"local/{r.name}" for r in roots], spec.repo_id, roots=roots, aggr_root=final)
    restore_gf_parts(final, roots)
    return final


# A tqdm frame: "desc:  40%|####      | 2/5 [00:01<00:02,  1.2it/s]" (redrawn after a carriage return).
_PROGRESS_FRAME = re.compile(r"^[^\n]*\d+%\|.*\|\s*\d+/\d+\s*\[[^\]]*\]\s*$")


@contextlib.contextmanager
def _without_progress_bars() -> Iterator[None]:
    """LeRobot's `aggregate_datasets` draws two tqdm bars of its own ("Validate all meta data", "Copy data and
    videos") that it offers no switch for; gfvla's own progress already covers the step. Its standard error is
    collected meanwhile and, after it, everything that is not a progress-bar frame is written through
    (warnings stay visible); `gfvla --verbose` (GFVLA_NATIVE_LOG_LEVEL=info) leaves the bars as they are."""
    if native_log_level() == "info":
        yield
        return
    buffer = io.StringIO()
    try:
        with contextlib.redirect_stderr(buffer):
            yield
    finally:
        kept = [
            line
            for line in re.split(r"[\r\n]+", buffer.getvalue())
            if line.strip() and not _PROGRESS_FRAME.match(line)
        ]
        if kept:
            sys.stderr.write("\n".join(kept) + "\n")


def restore_gf_parts(final: Path, shard_roots: list[Path]) -> None:
    """Language rows and meta/episodes gf.* columns of the aggregated dataset, re-applied when missing."""
    import pyarrow.parquet as pq
    from lerobot.datasets.language import LANGUAGE_PERSISTENT

    from gfvla_conversion.write.dataset_meta import restore_episode_columns, write_language_columns

    info = json.loads((final / "meta" / "info.json").read_text())
    data_files = DatasetFiles(final).data_files()
    has_language = LANGUAGE_PERSISTENT in info["features"] and all(
        LANGUAGE_PERSISTENT in pq.read_schema(f).names for f in data_files
    )
    if not has_language:
        rows: dict[int, list[dict]] = {}
        offset = 0
        for root in shard_roots:
            n = 0
            for _, t in DatasetFiles(root).tables(["episode_index", LANGUAGE_PERSISTENT]):
                for e, r in zip(
                    t.column("episode_index").to_pylist(), t.column(LANGUAGE_PERSISTENT).to_pylist()
                ):
                    rows.setdefault(offset + e, r)
                    n = max(n, e + 1)
            offset += n
        write_language_columns(final, rows)
    ep_files = DatasetFiles(final).episode_files()
    if not all(set(S.EP_COLUMNS) <= set(pq.read_schema(f).names) for f in ep_files):
        restore_episode_columns(final)


def finish(spec: RunSpec, report_path: Path | None = None, validate: str | None = "quick") -> dict:
    """The final dataset (the only chunk, or the aggregate of several), validated (`validate`: a
    `validate_dataset` level, None for none), the report, the rename to `out`, the partial directory removed."""
    out = Path(spec.out)
    chunks = complete_chunks(spec)
    if not chunks:
        first = skipped(spec)[:1]
        why = f" (first: {first[0]['source']}: {first[0]['error']})" if first else ""
        raise GfvlaError(f"{spec.out}: no source could be converted{why}; see the report and fix the sources")
    report = build_report(spec)  # before the chunks move
    final = spec.chunk_dir(chunks[0]) if len(chunks) == 1 else aggregate(spec, chunks)
    if validate:
        from gfvla_conversion.check.validate import has_errors, validate_dataset

        findings = validate_dataset(final, check_videos=False, level=validate)
        if has_errors(findings):
            errs = [str(f) for f in findings if f.severity == "error"]
            raise GfvlaError(
                f"{out}: the converted dataset fails validation ({errs[0]}; {len(errs)} error(s)); "
                f"this is a bug, please report it (kept in {final})"
            )
    atomic_json.atomic_write_json(report_path or out.with_name(out.name + ".report.json"), report)
    final.rename(out)
    remove_partial(spec.partial)
    return report


def remove_partial(partial: Path) -> None:
    """Remove `<out>.partial` after `<out>` is in place, run.json last (its presence with `<out>` existing is
    what tells --resume that a killed run had in fact finished)."""
    for p in sorted(partial.iterdir()) if partial.is_dir() else []:
        if p.name != "run.json":
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
    shutil.rmtree(partial, ignore_errors=True)
