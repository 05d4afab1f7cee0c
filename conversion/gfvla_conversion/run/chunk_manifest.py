"""A chunk's manifest and the states a chunk goes through, read from `<out>.partial/chunks/`.

A chunk is

* absent: nothing of it on disk;
* being written: `c<id>.partial/` (the writer's build directory) and `c<id>.progress.json` (sources finished);
* manifest written: `c<id>.json` is there, the dataset not yet renamed into place (killed in between);
* complete: the manifest and, if it converted any source, `c<id>/` with `meta/info.json`.

Both the manifest and the dataset appear by atomic renames, manifest first, so only a complete chunk is ever
read as one; anything else is discarded before the chunk is converted again (`discard_chunk`).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field

from gfvla_conversion.common import atomic_json
from gfvla_conversion.run.run_spec import RunSpec


@dataclass
class SourceResult:
    index: int
    source: str
    status: str  # "converted" | "skipped" | "done" (in a chunk completed by an earlier run) | "missing"
    episodes: int = 0
    frames: int = 0
    seconds: float = 0.0
    error: str | None = None
    detection_rate: dict = field(default_factory=dict)  # per entity, fraction of frames detected
    stamp_order: dict = field(default_factory=dict)  # trials: per reordered topic, `StampOrder.to_dict`


@dataclass
class ChunkManifest:
    """What a chunk holds: its sources, the converted ones (frames, detection rates) and the skipped ones (why)."""

    chunk: int
    sources: list[int] = field(default_factory=list)
    episodes: int = 0
    frames: int = 0
    # {index, source, frames, detection_rate[, stamp_order]}
    converted: list[dict] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)  # {index, source, stage, error}

    @classmethod
    def from_results(cls, chunk: int, sources: list[int], results: list[SourceResult]) -> ChunkManifest:
        converted = [r for r in results if r.status == "converted"]
        return cls(
            chunk=chunk,
            sources=list(sources),
            episodes=len(converted),
            frames=sum(r.frames for r in converted),
            converted=[
                {
                    "index": r.index,
                    "source": r.source,
                    "frames": r.frames,
                    "detection_rate": r.detection_rate,
                    **({"stamp_order": r.stamp_order} if r.stamp_order else {}),
                }
                for r in converted
            ],
            skipped=[
                {"index": r.index, "source": r.source, "stage": "convert", "error": r.error}
                for r in results
                if r.status == "skipped"
            ],
        )

    @classmethod
    def from_dict(cls, d: dict) -> ChunkManifest:
        return cls(
            chunk=d["chunk"],
            sources=list(d.get("sources", [])),
            episodes=d.get("episodes", 0),
            frames=d.get("frames", 0),
            converted=list(d.get("converted", [])),
            skipped=list(d.get("skipped", [])),
        )

    def to_dict(self) -> dict:
        return {
            "chunk": self.chunk,
            "sources": self.sources,
            "episodes": self.episodes,
            "frames": self.frames,
            "converted": self.converted,
            "skipped": self.skipped,
        }

    def results(self, elapsed: float = 0.0) -> list[SourceResult]:
        """Per-source results of this chunk's conversion (`elapsed`: the seconds to credit each converted one)."""
        return [
            SourceResult(d["index"], d["source"], "converted", 1, d["frames"], elapsed)
            for d in self.converted
        ] + [SourceResult(d["index"], d["source"], "skipped", error=d["error"]) for d in self.skipped]


def write_manifest(spec: RunSpec, manifest: ChunkManifest) -> None:
    atomic_json.atomic_write_json(spec.manifest_file(manifest.chunk), manifest.to_dict())


def write_progress(spec: RunSpec, c: int, done: int) -> None:
    atomic_json.atomic_write_json(spec.progress_file(c), {"done": done}, sync=False)


def read_manifest(spec: RunSpec, c: int) -> ChunkManifest | None:
    """The manifest of chunk `c` if the chunk is complete (manifest present and, if it holds episodes, the
    dataset renamed into place), else None."""
    f = spec.manifest_file(c)
    if not f.is_file():
        return None
    try:
        m = ChunkManifest.from_dict(json.loads(f.read_text()))
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return None
    if m.episodes and not (spec.chunk_dir(c) / "meta" / "info.json").is_file():
        return None  # killed between the manifest and the rename
    return m


def discard_chunk(spec: RunSpec, c: int) -> None:
    """Remove whatever an interrupted attempt at chunk `c` left (manifest first: it is what marks completion)."""
    spec.manifest_file(c).unlink(missing_ok=True)
    d = spec.chunk_dir(c)
    for p in (d, d.with_name(d.name + ".partial")):
        if p.exists():
            shutil.rmtree(p)
    spec.progress_file(c).unlink(missing_ok=True)


def manifests(spec: RunSpec) -> dict[int, ChunkManifest]:
    """Complete chunks' manifests by chunk id."""
    return {c: m for c in range(len(spec.chunks)) if (m := read_manifest(spec, c)) is not None}


def complete_chunks(spec: RunSpec) -> list[int]:
    """Ids of the complete chunks that hold episodes, in chunk (= source) order."""
    return [c for c, m in manifests(spec).items() if m.episodes]


def missing_chunks(spec: RunSpec) -> list[int]:
    return [c for c in range(len(spec.chunks)) if read_manifest(spec, c) is None]


def skipped(spec: RunSpec) -> list[dict]:
    """Every skipped source of the run (pre-scan and conversion), in source order."""
    out = list(spec.probe_skips)
    for m in manifests(spec).values():
        out += m.skipped
    return sorted(out, key=lambda d: d["index"])


def sources_finished(spec: RunSpec) -> int:
    """Sources finished so far (complete chunks plus the progress of chunks being written): progress bars."""
    n = 0
    for c, idx in enumerate(spec.chunks):
        if spec.manifest_file(c).is_file():
            n += len([i for i in idx if i not in spec.probe_skipped()])
            continue
        try:
            n += json.loads(spec.progress_file(c).read_text())["done"]
        except (OSError, ValueError, KeyError):
            pass
    return n


def run_results(spec: RunSpec, before: set[int], elapsed: float) -> list[SourceResult]:
    """Per-source results of a run from the chunk manifests (`before`: chunks complete when it started)."""
    results = []
    for c, idx in enumerate(spec.chunks):
        m = read_manifest(spec, c)
        if c in before or m is None:
            results += [SourceResult(i, spec.sources[i].path, "done" if m else "missing") for i in idx]
            continue
        results += m.results(elapsed)
    return results
