"""The sources of a run: finding them, keying them, reading one, and the cheap pre-scan that fixes the roster
and the cameras before any chunk is written (every chunk needs the same features).

The pre-scan asks, per source: trials, the topic map plus the object topics each bag holds; demos, the
perception back-end's `entities()` (markers.yaml, the two hands, a tracks file's header), and runs the reader
only for a back-end that can tell only by detecting.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from gfvla_conversion.common import schema as S
from gfvla_conversion.common.errors import naming, one_line
from gfvla_conversion.readers.timebase import RunTimeBase
from gfvla_conversion.run.run_spec import ReaderOptions
from gfvla_conversion.write.background_import import torch_pending, wait_for_torch
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity


def _is_demo(p: Path) -> bool:
    return p.is_dir() and (p / "meta.json").is_file()


def _is_bag(p: Path) -> bool:
    return (p.is_file() and p.suffix == ".mcap") or (p.is_dir() and (p / "metadata.yaml").is_file())


def expand_sources(kind: str, paths: list[Path]) -> list[Path]:
    """Demo folders or bags, each given directly or as a parent folder holding several (sorted by name)."""
    if not paths:
        raise GfvlaError(
            f"convert {kind}: no sources given; pass "
            f"{'demo folders' if kind == 'demos' else '.mcap files or rosbag2 folders'} or their parent"
        )
    is_one = _is_demo if kind == "demos" else _is_bag
    what = (
        "demo folder (with meta.json)"
        if kind == "demos"
        else ".mcap file or rosbag2 folder (with metadata.yaml)"
    )
    out: list[Path] = []
    for p in paths:
        if not p.exists():
            raise GfvlaError(f"{p}: no such file or folder; check the source path")
        if is_one(p):
            out.append(p)
            continue
        children = sorted(c for c in p.iterdir() if is_one(c)) if p.is_dir() else []
        if not children:
            raise GfvlaError(
                f"{p}: is neither a {what} nor a folder holding some; pass the sources themselves"
            )
        out += children
    seen: dict[Path, Path] = {}
    for p in out:
        r = p.resolve()
        if r in seen:
            raise GfvlaError(f"{p}: given twice (also as {seen[r]}); pass every source once")
        seen[r] = p
    return out


def source_key(path: Path) -> str:
    """sha256 of the resolved path, size and mtime (of every file, for a folder): cheap, changes with the source."""
    h = hashlib.sha256(str(path.resolve()).encode())
    files = [path] if path.is_file() else sorted(f for f in path.rglob("*") if f.is_file())
    for f in files:
        st = f.stat()
        h.update(f"\0{f.relative_to(path) if f != path else ''}\0{st.st_size}\0{st.st_mtime_ns}".encode())
    return h.hexdigest()


def reader_options(
    kind: str,
    *,
    topic_map: Path | None,
    backend: str,
    backend_options: dict,
    stamp_tolerance_s: float | None = None,
) -> ReaderOptions:
    """The reader's options as stored in the run spec, after refusing a bad recipe or back-end up front."""
    if kind == "trials":
        from gfvla_conversion.readers.stamps import DEFAULT_STAMP_TOLERANCE_S
        from gfvla_conversion.readers.topic_map import load_topic_map

        load_topic_map(topic_map)
        return ReaderOptions(
            topic_map=str(Path(topic_map).resolve()),
            stamp_tolerance_s=DEFAULT_STAMP_TOLERANCE_S if stamp_tolerance_s is None else stamp_tolerance_s,
        )
    from gfvla_conversion.perception import create_backend

    create_backend(backend, backend_options)  # an unknown back-end or option
    return ReaderOptions(backend=backend, backend_options=backend_options)


def run_time_base(kind: str, reader: ReaderOptions, fps: float | None) -> RunTimeBase:
    """The run's time base from --fps `fps` (trials: and the topic map), once, before any source is read."""
    from gfvla_conversion.readers import timebase

    if kind == "trials":
        from gfvla_conversion.readers.topic_map import load_topic_map

        return timebase.trials_time_base(load_topic_map(reader.topic_map), fps, reader.topic_map)
    return timebase.demos_time_base(fps)


def decode_cameras_now(episode):
    """The episode with its camera frames decoded now, in the reading thread, where `FRAME_BUDGET` has room (a
    trial's images are otherwise decoded from the bag while the writer adds its frames, on the path every
    episode waits for). The frames are the same either way; a stream that does not fit is decoded by the writer."""
    from gfvla_conversion.readers.demo_frames import KeptFrames

    for name, stream in list(episode.cameras.items()):
        kept = KeptFrames(stream, stream.height * stream.width * 3)
        if kept.keep_now():
            episode.cameras[name] = kept
    return episode


def read_source(kind: str, path: str | Path, reader: ReaderOptions, time_base: RunTimeBase):
    """The SourceEpisode of one source, at the run's time base."""
    # The readers' SciPy calls look at torch: never at a half-imported one. While it is imported, a demo's
    # frames are decoded (mostly outside the interpreter lock, on the core the import leaves idle).
    if kind == "trials":
        from gfvla_conversion.readers.trials import read_trial

        wait_for_torch()
        from gfvla_conversion.readers.stamps import DEFAULT_STAMP_TOLERANCE_S

        tolerance = (
            DEFAULT_STAMP_TOLERANCE_S if reader.stamp_tolerance_s is None else reader.stamp_tolerance_s
        )
        return decode_cameras_now(read_trial(path, reader.topic_map, time_base.dataset_fps, tolerance))
    from gfvla_conversion.readers.demos import read_demo

    episode = read_demo(
        path,
        reader.backend,
        backend_options=reader.backend_options or None,
        wait_while_decoding=wait_for_torch if torch_pending() else None,
    )
    if time_base.dataset_fps is not None:
        from gfvla_conversion.readers.timebase import demo_at_rate

        episode = demo_at_rate(episode, time_base.dataset_fps)
    return episode


# ---- the pre-scan ----


@dataclass
class Probe:
    entities: list[Entity]
    fps: float
    cameras: list[S.CameraSpec]


def _probe_trial(path: Path, reader: ReaderOptions, time_base: RunTimeBase, want_cameras: bool) -> Probe:
    from gfvla_conversion.readers.bags import decode_image, open_bag
    from gfvla_conversion.readers.topic_map import load_topic_map
    from gfvla_conversion.readers.trials import check_bag_topics

    tm = load_topic_map(reader.topic_map)
    bag = open_bag(path)
    topics = check_bag_topics(bag, tm)  # before decoding any image
    cams = []
    if want_cameras:
        for cam in tm.cameras:
            m = next(iter(bag.messages([cam.topic])), None)
            if m is None:
                raise GfvlaError(
                    f"{path}: {cam.topic} holds no image; record the camera or drop it from the map"
                )
            h, w = decode_image(m.decode(), m.type, f"{m.file}: {cam.topic} message 0").shape[:2]
            cams.append(S.CameraSpec(cam.name, int(h), int(w)))
    ents = [Entity(n, k, lab) for n, k, lab in topics.entities(tm)]
    return Probe(ents, float(time_base.dataset_fps), cams)


def _probe_demo(path: Path, reader: ReaderOptions, time_base: RunTimeBase, want_cameras: bool) -> Probe:
    from gfvla_conversion.perception import create_backend
    from gfvla_conversion.readers.demos import open_rgb, read_meta

    meta = read_meta(path)
    n = int(meta["num_frames"])
    names = list(meta.get("cameras") or sorted(p.name for p in (path / "cameras").glob("*") if p.is_dir()))
    cams = []
    if want_cameras:
        if not names:
            raise GfvlaError(f"{path}: no cameras/<cam>/ folder; a demo needs at least one RGB camera")
        for cam in names:
            cdir = path / "cameras" / cam
            rgb = open_rgb(cdir, n)
            cams.append(S.CameraSpec(cam, int(rgb.height), int(rgb.width), depth=(cdir / "depth").is_dir()))
    ents = create_backend(reader.backend, reader.backend_options).entities(path)
    if ents is None:  # no cheap way: run the reader (perception) once for its entities
        ents = list(read_source("demos", path, reader, time_base).tracks.entities)
    if time_base.dataset_fps is None:
        return Probe(ents, float(meta["fps"]), cams)
    from gfvla_conversion.readers.timebase import stride_for

    stride_for(float(meta["fps"]), float(time_base.dataset_fps), str(path))
    return Probe(ents, float(time_base.dataset_fps), cams)


def probe_source(
    kind: str, path: Path, reader: ReaderOptions, time_base: RunTimeBase, want_cameras: bool
) -> Probe:
    return (_probe_trial if kind == "trials" else _probe_demo)(path, reader, time_base, want_cameras)


@dataclass
class Scan:
    """The pre-scan of every source: the readable ones' probes (by source path) and the refused ones."""

    probes: dict[str, Probe]
    skips: list[dict]  # {index, source, stage: "scan", error}

    @property
    def first(self) -> Probe:
        """The first readable source's probe: its cameras and fps are the dataset's."""
        return next(iter(self.probes.values()))

    def roster(self) -> S.Roster:
        """The union of the readable sources' entities, in source order."""
        return S.Roster.union((path, p.entities) for path, p in self.probes.items())


def scan_sources(
    kind: str, sources: list, reader: ReaderOptions, time_base: RunTimeBase, on_error: str, progress: bool
) -> Scan:
    """Probe every source (`PlannedSource`s), cameras from the first readable one. A source that cannot be
    read stops the run (`on_error` "fail") or is recorded as skipped."""
    probes: dict[str, Probe] = {}
    skips: list[dict] = []
    it = sources
    if progress:
        from tqdm import tqdm

        it = tqdm(sources, desc="scan sources", unit="src", leave=False)
    for s in it:
        try:
            p = probe_source(kind, Path(s.path), reader, time_base, want_cameras=not probes)
        except Exception as exc:  # noqa: BLE001 -- every source error is reported or stops the run
            if on_error == "fail":
                raise GfvlaError(naming(s.path, one_line(exc))) from None
            skips.append({"index": s.index, "source": s.path, "stage": "scan", "error": one_line(exc)})
            continue
        probes[s.path] = p
    if not probes:
        raise GfvlaError(
            f"convert {kind}: none of the {len(sources)} source(s) can be read "
            f"(first: {naming(skips[0]['source'], skips[0]['error'])})"
        )
    return Scan(probes, skips)
