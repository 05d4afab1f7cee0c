"""`gfvla enrich DATASET --tracks DIR --out NEW`: the gfvla columns for an existing LeRobot v3 dataset.

Tracks: a folder holding one tracks file per episode, `episode_<N>.parquet` (or `.csv`; `N` is the episode
index, zero padding allowed), in the engine's tracks format (docs/engine.md), on the dataset's frame grid:
tracks at another fps are resampled, and then they must have exactly the episode's number of frames.

What is added (docs/dataset_schema.md): `observation.scene_graph`, `observation.environment_state` (only when
the dataset has none), every `gf.*` column, the language rows (plan, subtasks, motions; appended to rows the
dataset already has) and the meta/episodes `gf.*` columns. State, action, cameras and every existing column
are kept as they are. The new dataset is written by LeRobot's `modify_features` into `<out>.partial`, then
stats are recomputed for the numeric columns and it is renamed to `<out>`; the input is never changed.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError
from gfvla_dataset import DatasetFiles

_NAME = re.compile(r"^episode_(\d+)\.(parquet|csv)$")


@dataclass
class EnrichResult:
    out: Path
    episodes: int
    frames: int
    seconds: float
    skipped: list[dict] = field(default_factory=list)


def find_tracks(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        raise GfvlaError(f"{folder}: not a folder; --tracks takes a folder of episode_<N>.parquet files")
    out: dict[int, Path] = {}
    for f in sorted(folder.iterdir()):
        m = _NAME.match(f.name)
        if m:
            n = int(m.group(1))
            if n in out:
                raise GfvlaError(f"{f}: a second tracks file for episode {n} (also {out[n].name}); keep one")
            out[n] = f
    if not out:
        raise GfvlaError(
            f"{folder}: holds no episode_<N>.parquet (or .csv) tracks files; name one per episode"
        )
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# LeRobot stores timestamps as float32: tracks that reuse them measure a 30 fps episode at 30.000029 fps, and
# resampling them onto the exact grid can drop the last frame. Rates this close are the dataset's own.
SAME_RATE_TOLERANCE = 1e-4


def on_dataset_grid(tracks, fps: int):
    """The tracks with timestamps exactly frame_index / fps from their first frame (rate within tolerance)."""
    import dataclasses

    f = np.asarray(tracks.frame_index, dtype=np.int64)
    timestamp = float(tracks.timestamp[0]) + (f - f[0]) / float(fps)
    return dataclasses.replace(tracks, timestamp=timestamp, fps=float(fps))


def enrich(dataset: Path, tracks_dir: Path, out: Path, **options) -> EnrichResult:
    """`_enrich` holding the output's lock: a second run on the same `out` is refused while this one writes."""
    from gfvla_conversion.run.output_lock import OutputLock

    with OutputLock(out):
        return _enrich(dataset, tracks_dir, out, **options)


def _enrich(
    dataset: Path,
    tracks_dir: Path,
    out: Path,
    *,
    repo_id: str | None = None,
    config: Path | None = None,
    entities: Path | None = None,
    on_error: str = "fail",
    progress: bool = True,
    source: dict | None = None,
) -> EnrichResult:
    """`source`: where the input came from (a Hub repo's id, revision and commit), kept in every episode's
    provenance metadata as `dataset_source`."""
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_tools import delete_episodes, modify_features, recompute_stats

    from gfvla_conversion.run.roster_file import read_roster_file
    from gfvla_conversion.write.dataset_meta import (
        episode_columns,
        write_episode_columns,
        write_language_columns,
    )
    from gfvla_conversion.write.episode_rows import (
        Origin,
        episode_constants,
        graph_rows,
        language_rows,
        plan_dict,
    )
    from gfvla_data.config import EngineConfig
    from gfvla_data.pipeline import analyze
    from gfvla_data.tracks import read_tracks, resample_tracks

    t_start = time.perf_counter()
    dataset, tracks_dir, out = Path(dataset), Path(tracks_dir), Path(out)
    partial = out.with_name(out.name + ".partial")
    if out.exists():
        raise GfvlaError(f"{out}: already exists; choose a new --out or remove it")
    if partial.exists():
        raise GfvlaError(f"{partial}: left by an interrupted enrich; remove it and run again")
    if not (dataset / "meta" / "info.json").is_file():
        raise GfvlaError(f"{dataset}: no meta/info.json; pass the root of a LeRobot v3 dataset")
    try:
        src = LeRobotDataset(repo_id or f"local/{dataset.name}", root=dataset, video_backend="pyav")
    except Exception as exc:  # noqa: BLE001 -- LeRobot raises many types for a bad dataset
        raise GfvlaError(
            f"{dataset}: LeRobot cannot load it ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
            "pass a LeRobot v3.0 dataset (lerobot-edit-dataset can convert older ones)"
        ) from None
    feats = src.meta.features
    already = [k for k in feats if k.startswith("gf.") or k == S.GRAPH_ENCODING]
    if already:
        raise GfvlaError(
            f"{dataset}: already has gfvla columns ({already[0]}, ...); enrich the original dataset"
        )
    cfg = EngineConfig.from_file(config) if config else EngineConfig()
    cfg.validate()
    files = find_tracks(tracks_dir)
    fps = int(src.meta.fps)
    episodes = src.meta.episodes
    n_eps = src.meta.total_episodes

    # 1. Per episode: tracks -> engine analysis (fail, or note the episode to drop).
    tracks, skipped = {}, []

    def refuse(ep: int, msg: str) -> None:
        if on_error == "fail":
            raise GfvlaError(msg)
        skipped.append(
            {
                "index": ep,
                "source": str(files.get(ep, tracks_dir / f"episode_{ep}.parquet")),
                "stage": "tracks",
                "error": msg,
            }
        )

    lengths = {int(episodes[i]["episode_index"]): int(episodes[i]["length"]) for i in range(n_eps)}
    for ep, length in lengths.items():
        f = files.get(ep)
        if f is None:
            refuse(
                ep,
                f"{tracks_dir}: no episode_{ep}.parquet for episode {ep} of {dataset}; add it or pass "
                "--on-error skip to drop the episode",
            )
            continue
        try:
            tr = read_tracks(f)
            if abs(tr.fps - fps) <= SAME_RATE_TOLERANCE * fps:
                tr = on_dataset_grid(tr, fps)  # the dataset's own (float32) timestamps: no resampling
            else:
                tr = resample_tracks(tr, fps)
            if tr.num_frames != length:
                raise GfvlaError(
                    f"{f}: {tr.num_frames} frames at {fps} fps but episode {ep} has {length}; the "
                    "tracks must cover exactly the episode's frames"
                )
        except GfvlaError as exc:
            refuse(ep, str(exc))
            continue
        tracks[ep] = tr
    extra = sorted(set(files) - set(lengths))
    if extra:
        raise GfvlaError(
            f"{files[extra[0]]}: episode {extra[0]} is not in {dataset} ({n_eps} episodes); "
            "remove the file or fix its number"
        )
    if not tracks:
        raise GfvlaError(f"{dataset}: no episode has usable tracks; nothing to enrich")
    roster = read_roster_file(entities) if entities else S.Roster.from_tracks(*tracks.values())
    spec = S.DatasetSpec(
        roster=roster,
        fps=fps,
        cameras=(),
        planar=bool(cfg.planar),
        robot_type=src.meta.robot_type or S.DEFAULT_ROBOT_TYPE,
    )
    all_features = S.build_features(spec)
    keys = [S.GRAPH_ENCODING, *(k for k in all_features if k.startswith("gf."))]
    if S.ENV_STATE not in feats:
        keys.insert(1, S.ENV_STATE)

    work = src
    tmp_dropped = None
    kept = sorted(tracks)
    if skipped:  # drop the episodes without tracks first (LeRobot renumbers the rest 0..K-1 in order)
        tmp_dropped = out.with_name(out.name + ".dropping")
        shutil.rmtree(tmp_dropped, ignore_errors=True)
        work = delete_episodes(
            src, [d["index"] for d in skipped], output_dir=tmp_dropped, repo_id=f"local/{out.name}_dropping"
        )
    renumber = {old: new for new, old in enumerate(kept)}

    # 2. Per-frame values, in the order modify_features consumes them (data files sorted, rows in file order).
    per_ep: dict[int, dict[str, list]] = {}
    language: dict[int, list[dict]] = {}
    ep_cols: dict[int, dict] = {}
    it = kept
    if progress:
        from tqdm import tqdm

        it = tqdm(kept, desc="enrich", unit="ep")
    for old in it:
        ep = renumber[old]
        tr = tracks[old]
        row = episodes[[int(episodes[i]["episode_index"]) for i in range(n_eps)].index(old)]
        instruction = (row.get("tasks") or [""])[0]
        analysis = analyze(tr, cfg, instruction)
        origin = Origin(
            source=str(files[old]),
            source_sha256=_sha256(files[old]),
            kind="recorded",
            perception="tracks",
            entities=tr.names,
            metadata={
                "dataset": str(dataset.resolve()),
                "episode_index": old,
                **({"dataset_source": source} if source else {}),
            },
        )
        constants = episode_constants(origin, analysis, spec, cfg)
        cols: dict[str, list] = {k: [] for k in keys}
        for r in graph_rows(files[old], tr, analysis, spec):
            r.update(constants)
            for k in keys:
                cols[k].append(r[k])
        per_ep[ep] = cols
        language[ep] = language_rows(analysis, fps, plan_dict(analysis))
        ep_cols[ep] = episode_columns(
            constants[S.GF_PLAN], constants[S.GF_SEGMENTS], constants[S.GF_PROVENANCE]
        )

    order = []
    for _, tb in DatasetFiles(work.root).tables(["episode_index", "frame_index"]):
        order += zip(tb.column("episode_index").to_pylist(), tb.column("frame_index").to_pylist())
    add = {}
    for k in keys:
        info = {kk: vv for kk, vv in all_features[k].items()}
        info["shape"] = list(info["shape"])
        if info["dtype"] == "string":
            values = np.empty(len(order), dtype=object)
            for i, (e, fi) in enumerate(order):
                values[i] = per_ep[e][k][fi]
        else:
            values = np.stack([per_ep[e][k][fi] for e, fi in order])
        add[k] = (values, info)

    # 3. The new dataset: LeRobot's modify_features, then the language rows, episode columns and stats.
    try:
        new = modify_features(
            work, add_features=add, output_dir=partial, repo_id=repo_id or f"local/{out.name}"
        )
        from lerobot.datasets.language import LANGUAGE_PERSISTENT

        if LANGUAGE_PERSISTENT in feats:  # keep the dataset's own rows (e.g. from lerobot-annotate)
            existing: dict[int, list] = {}
            for _, tb in DatasetFiles(partial).tables(["episode_index", LANGUAGE_PERSISTENT]):
                for e, rows in zip(
                    tb.column("episode_index").to_pylist(), tb.column(LANGUAGE_PERSISTENT).to_pylist()
                ):
                    existing.setdefault(e, rows or [])
            for e, rows in existing.items():
                language[e] = sorted(rows + language.get(e, []), key=lambda r: (r["timestamp"], r["style"]))
        write_language_columns(partial, language)
        write_episode_columns(partial, ep_cols)
        new = LeRobotDataset(new.repo_id, root=partial, video_backend="pyav")
        recompute_stats(new, skip_image_video=True)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    finally:
        if tmp_dropped is not None:
            shutil.rmtree(tmp_dropped, ignore_errors=True)
    frames = len(order)
    return EnrichResult(out, len(kept), frames, time.perf_counter() - t_start, skipped)
