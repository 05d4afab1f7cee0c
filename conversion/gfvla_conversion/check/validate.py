"""`gfvla validate DATASET`: everything LeRobot's loader assumes of a v3.0 dataset (here), plus the gfvla
columns (`validate_gfvla.py`).

Returns a list of `Finding`s (file relative to the dataset root, message, severity); the CLI prints them and
exits non-zero when any is an error. Checks degrade gracefully: a file that cannot be read is one finding, and
the checks that need it are skipped rather than crashing.

LeRobot side: info.json fields and totals, tasks, meta/episodes (contiguous indices, lengths summing to
total_frames, referenced files present), every data parquet readable with the declared columns and vector
widths, frame_index / index / timestamp = frame_index / fps per episode, video files present and decodable
with enough frames at the declared size for every episode's span, stats.json readable, language row
invariants. gfvla side: feature shapes against the roster in gf.provenance, every gf.scene_graph against its
JSON Schema, per-episode constants (plan, segments, provenance) present and constant, indices and relation
codes in range, and the meta/episodes gf.* columns in step with the frames.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gfvla_conversion.check.validate_findings import (
    MAX_FINDINGS_PER_CHECK,
    Finding,
    FindingLog,
    rel_path,
    short_error,
)
from gfvla_conversion.check.validate_gfvla import check_gfvla
from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError
from gfvla_dataset import DatasetFiles, spans_by_file, video_features, video_spans

DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
TIMESTAMP_TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s
SPAN_TOLERANCE_FRAMES = 0.5


# ------------------------------------------------------------------------------------------------------------


def _check_info(root: Path, rep: FindingLog) -> dict | None:
    path = root / "meta" / "info.json"
    if not path.exists():
        rep.error("meta/info.json", "missing; this is not a LeRobot dataset (or it was never finalized)")
        return None
    try:
        info = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        rep.error(
            "meta/info.json", f"cannot be read ({short_error(exc)}); restore it from a backup or reconvert"
        )
        return None
    where = "meta/info.json"
    if info.get("codebase_version") != "v3.0":
        version = info.get("codebase_version")
        hint = (
            (
                "; convert it with LeRobot's converter: python -m "
                "lerobot.scripts.convert_dataset_v21_to_v30 "
                f"--repo-id=<name> --root={root} --push-to-hub=false"
            )
            if str(version).startswith("v2")
            else ""
        )
        rep.error(where, f"codebase_version is {version!r}, LeRobot 0.6.1 reads 'v3.0'{hint}")
        if str(version).startswith("v2"):
            return None  # a v2.x layout (jsonl metadata) fails every v3 check below: the converter is the fix
    fps = info.get("fps")
    if not isinstance(fps, int) or fps <= 0:
        rep.error(where, f"fps {fps!r} is not a positive integer")
        return None
    feats = info.get("features")
    if not isinstance(feats, dict):
        rep.error(where, "has no 'features' mapping")
        return None
    for key in DEFAULT_FEATURES:
        if key not in feats:
            rep.error(where, f"feature {key!r} (a LeRobot default) is missing")
    for key in ("total_episodes", "total_frames", "total_tasks"):
        if not isinstance(info.get(key), int) or info[key] < 0:
            rep.error(where, f"{key} {info.get(key)!r} is not a non-negative integer")
            return None
    if not info.get("data_path"):
        rep.error(where, "data_path is missing")
        return None
    if any(ft.get("dtype") == "video" for ft in feats.values()) and not info.get("video_path"):
        rep.error(where, "video features are declared but video_path is missing")
        return None
    for key, ft in feats.items():
        if "/" in key:
            rep.error(where, f"feature name {key!r} contains '/', which LeRobot refuses")
        if key.startswith("observation.") and ft.get("dtype") == "string":
            rep.error(
                where,
                f"string feature {key!r} under observation.: it would reach policies and break "
                "delta_timestamps; move it outside observation.",
            )
    return info


def _check_tasks(root: Path, info: dict, rep: FindingLog) -> None:
    path = root / "meta" / "tasks.parquet"
    if not path.exists():
        rep.error("meta/tasks.parquet", "missing")
        return
    try:
        t = pq.read_table(path)
    except Exception as exc:
        rep.error("meta/tasks.parquet", f"cannot be read ({short_error(exc)})")
        return
    if t.num_rows != info["total_tasks"]:
        rep.error(
            "meta/info.json", f"total_tasks is {info['total_tasks']} but meta/tasks.parquet has {t.num_rows}"
        )


def _load_episodes(root: Path, info: dict, rep: FindingLog) -> dict[str, np.ndarray] | None:
    files = DatasetFiles(root).episode_files()
    if not files:
        rep.error("meta/episodes", "no episodes parquet files")
        return None
    tables = []
    for f in files:
        try:
            tables.append(pq.read_table(f))
        except Exception as exc:
            rep.error(
                rel_path(root, f),
                f"cannot be read ({short_error(exc)}); the file is damaged, reconvert the dataset",
            )
    if len(tables) != len(files):
        return None
    try:
        table = pa.concat_tables(tables, promote_options="default")
    except Exception as exc:
        rep.error("meta/episodes", f"files have incompatible schemas ({short_error(exc)})")
        return None
    need = [
        "episode_index",
        "length",
        "dataset_from_index",
        "dataset_to_index",
        "data/chunk_index",
        "data/file_index",
    ]
    missing = [c for c in need if c not in table.column_names]
    if missing:
        rep.error("meta/episodes", f"columns {missing} are missing")
        return None
    table = table.sort_by("episode_index")
    eps = {
        c: table.column(c).to_numpy(zero_copy_only=False)
        for c in table.column_names
        if not c.startswith("stats/")
    }
    n = len(eps["episode_index"])
    if n != info["total_episodes"]:
        rep.error("meta/info.json", f"total_episodes is {info['total_episodes']} but meta/episodes lists {n}")
    if not np.array_equal(eps["episode_index"], np.arange(n)):
        rep.error("meta/episodes", "episode_index is not 0..N-1 without gaps or repeats")
    total = int(eps["length"].sum())
    if total != info["total_frames"]:
        rep.error(
            "meta/info.json",
            f"total_frames is {info['total_frames']} but the episodes' lengths sum to {total}",
        )
    span = eps["dataset_to_index"] - eps["dataset_from_index"]
    bad = np.flatnonzero(span != eps["length"])
    for i in bad[:MAX_FINDINGS_PER_CHECK]:
        rep.error(
            "meta/episodes",
            f"episode {eps['episode_index'][i]}: dataset_to_index - dataset_from_index = "
            f"{span[i]} but length is {eps['length'][i]}",
        )
    if n and (
        eps["dataset_from_index"][0] != 0
        or np.any(eps["dataset_from_index"][1:] != eps["dataset_to_index"][:-1])
    ):
        rep.error("meta/episodes", "dataset_from_index / dataset_to_index are not contiguous from 0")
    return eps


def _check_data(
    root: Path, info: dict, eps: dict, rep: FindingLog, quick: bool = False
) -> dict[str, pa.Table]:
    """Read every data file; check columns, widths and per-episode frame bookkeeping. Returns the readable tables.

    `quick` reads only what the checks need: not gf.scene_graph, and not the fixed-size vector columns whose
    width the parquet schema shows (the returned tables then lack those columns)."""
    feats = info["features"]
    fps = info["fps"]
    stored = [k for k, ft in feats.items() if ft.get("dtype") != "video"]
    files = DatasetFiles(root)
    by_file: dict[str, list[int]] = defaultdict(list)
    for i in range(len(eps["episode_index"])):
        path = files.data_file(int(eps["data/chunk_index"][i]), int(eps["data/file_index"][i]), info=info)
        by_file[rel_path(root, path)].append(i)
    on_disk = {rel_path(root, p) for p in files.data_files()}
    for orphan in sorted(on_disk - set(by_file)):
        rep.warning(orphan, "no episode refers to this data file")
    tables = {}
    for rel, rows in sorted(by_file.items()):
        path = root / rel
        if not path.exists():
            rep.error(
                rel, f"missing (episodes {[int(eps['episode_index'][i]) for i in rows][:5]} point to it)"
            )
            continue
        try:
            schema = pq.read_schema(path)
            names = list(schema.names)
            if quick:
                keep = {S.GF_RELATION, S.GF_PRIMITIVE_INDEX, S.GF_SUBTASK_INDEX}  # range-checked per frame
                skip = {S.GF_SCENE_GRAPH} | {
                    n for n in names if n not in keep and pa.types.is_fixed_size_list(schema.field(n).type)
                }
                table = pq.read_table(path, columns=[n for n in names if n not in skip])
            else:
                table = pq.read_table(path)
        except Exception as exc:
            rep.error(
                rel,
                f"cannot be read ({short_error(exc)}); the file is truncated or damaged, reconvert the "
                "dataset",
            )
            continue
        tables[rel] = table
        missing = [k for k in stored if k not in names]
        if missing:
            rep.error(rel, f"columns {missing} declared in meta/info.json are missing")
        extra = [k for k in names if k not in feats]
        if extra:
            rep.error(rel, f"columns {extra} are not declared in meta/info.json features")
        for key in stored:
            if key not in names:
                continue
            shape = tuple(feats[key].get("shape") or ())
            typ = schema.field(key).type
            if (
                len(shape) == 1
                and shape[0] > 1
                and feats[key].get("dtype") not in ("string", "language", "image")
            ):
                if pa.types.is_fixed_size_list(typ):
                    ok = typ.list_size == shape[0]
                elif (pa.types.is_list(typ) or pa.types.is_large_list(typ)) and key in table.column_names:
                    # merge/aggregate rewrites fixed-size lists as plain lists: check every row's length
                    lengths = pc.list_value_length(table.column(key)).to_numpy(zero_copy_only=False)
                    ok = bool(np.all(lengths == shape[0]))
                else:
                    ok = False
                if not ok:
                    rep.error(
                        rel, f"column {key!r} ({typ}) does not hold {shape[0]} values per frame as declared"
                    )
        want_rows = int(sum(eps["length"][i] for i in rows))
        if table.num_rows != want_rows:
            rep.error(rel, f"holds {table.num_rows} frames but its episodes' lengths sum to {want_rows}")
        if any(k not in table.column_names for k in DEFAULT_FEATURES):
            continue
        ep_col = table.column("episode_index").to_numpy()
        fi = table.column("frame_index").to_numpy()
        idx = table.column("index").to_numpy()
        ts = table.column("timestamp").to_numpy().astype(np.float64)
        bad_ts = np.flatnonzero(np.abs(ts - fi / fps) > TIMESTAMP_TOLERANCE_S)
        for j in bad_ts[:MAX_FINDINGS_PER_CHECK]:
            rep.error(
                rel,
                f"episode {ep_col[j]} frame {fi[j]}: timestamp {ts[j]:.6f} != frame_index / fps "
                f"= {fi[j] / fps:.6f}",
                key="timestamp",
            )
        task_ix = table.column("task_index").to_numpy()
        if len(task_ix) and (task_ix.min() < 0 or task_ix.max() >= info["total_tasks"]):
            rep.error(rel, f"task_index outside 0..{info['total_tasks'] - 1}")
        for i in rows:
            e = int(eps["episode_index"][i])
            sel = np.flatnonzero(ep_col == e)
            n = int(eps["length"][i])
            if len(sel) != n:
                rep.error(rel, f"episode {e}: {len(sel)} frames, meta/episodes says {n}", key="ep_len")
                continue
            if not np.array_equal(fi[sel], np.arange(n)):
                rep.error(rel, f"episode {e}: frame_index is not 0..{n - 1}", key="frame_index")
            start = int(eps["dataset_from_index"][i])
            if not np.array_equal(idx[sel], np.arange(start, start + n)):
                rep.error(rel, f"episode {e}: index is not {start}..{start + n - 1}", key="index")
    return tables


def _video_frames(path: Path) -> tuple[int, int, int]:
    """(frames, height, width) of the first video stream; counts by demuxing when the header has no count."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        frames = s.frames or sum(1 for p in c.demux(s) if p.size)
        return int(frames), int(s.height), int(s.width)


def _check_videos(root: Path, info: dict, eps: dict, rep: FindingLog) -> None:
    fps = info["fps"]
    for key, ft in video_features(info).items():
        spans = video_spans(info, eps, key)
        if spans is None:
            rep.error("meta/episodes", f"video columns for {key!r} are missing")
            continue
        for sp in spans:
            got = (sp.end_s - sp.start_s) * fps
            if abs(got - sp.length) > SPAN_TOLERANCE_FRAMES:
                rep.error(
                    "meta/episodes",
                    f"episode {sp.episode}: {key} span {sp.start_s:.3f}-{sp.end_s:.3f} s "
                    f"is {got:.1f} frames, the episode has {sp.length}",
                    key="span",
                )
        h, w = (ft.get("shape") or [None, None])[:2]
        missing: list[str] = []
        for rel, file_spans in sorted(spans_by_file(spans).items()):
            path = root / rel
            if not path.exists():
                missing.append(rel)
                if len(missing) <= MAX_FINDINGS_PER_CHECK:
                    rep.error(
                        rel,
                        f"missing; episodes {[sp.episode for sp in file_spans][:5]} need it "
                        "(restore the file or reconvert)",
                    )
                continue
            try:
                frames, vh, vw = _video_frames(path)
            except Exception as exc:
                rep.error(
                    rel,
                    f"cannot be decoded ({short_error(exc)}); the video is damaged, reconvert the dataset",
                )
                continue
            if (vh, vw) != (h, w):
                rep.error(rel, f"video is {vh}x{vw}, the feature {key!r} declares {h}x{w}")
            end = max(sp.end_s for sp in file_spans) * fps
            if frames + SPAN_TOLERANCE_FRAMES < end:
                rep.error(rel, f"has {frames} frames but its episodes' spans reach frame {end:.1f}")
        if len(missing) > MAX_FINDINGS_PER_CHECK:
            rep.error(
                info["video_path"],
                f"{len(missing)} video files of {key!r} are missing in all "
                f"({len(missing) - MAX_FINDINGS_PER_CHECK} more not "
                f"listed){missing_videos_hint(root, missing)}",
            )
        elif missing:
            hint = missing_videos_hint(root, missing)
            if hint:
                rep.error(info["video_path"], f"video files of {key!r} are missing{hint}")


def missing_videos_hint(root: Path, missing: list[str]) -> str:
    """Where the missing files seem to be (a file of the same name elsewhere under the root), as advice."""
    name = Path(missing[0]).name
    feature_dir = Path(missing[0]).parts[1] if len(Path(missing[0]).parts) > 1 else ""
    for candidate in sorted(root.rglob(name))[:50]:
        rel = candidate.relative_to(root)
        if feature_dir in rel.parts or len(missing) == 1:
            return (
                f"; a file of that name is at {rel.as_posix()}, but meta/info.json's video_path is "
                f"{_video_template(root)!r}: move the videos there or fix video_path"
            )
    return ""


def _video_template(root: Path) -> str:
    try:
        return json.loads((root / "meta" / "info.json").read_text()).get("video_path", "?")
    except (OSError, json.JSONDecodeError):
        return "?"


def _check_stats(root: Path, info: dict, rep: FindingLog) -> None:
    path = root / "meta" / "stats.json"
    if not path.exists():
        rep.warning(
            "meta/stats.json",
            "missing; policies need it for normalization "
            "(lerobot-edit-dataset --operation.type recompute_stats)",
        )
        return
    try:
        stats = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        rep.error(
            "meta/stats.json",
            f"cannot be read ({short_error(exc)}); recompute it with lerobot-edit-dataset "
            "--operation.type recompute_stats",
        )
        return
    _check_input_spread(stats, info, rep)


def _check_input_spread(stats: dict, info: dict, rep: FindingLog) -> None:
    """Policy inputs whose std is below their physical resolution: LeRobot's normalizer divides by it."""
    from gfvla_dataset.stats_guard import RESOLUTION, tiny_spread

    by_feature: dict[str, list[str]] = defaultdict(list)
    for c in tiny_spread(stats, info.get("features"), below=RESOLUTION):
        by_feature[c.feature].append(c.name)
    for feature, names in by_feature.items():
        rep.warning(
            "meta/stats.json",
            f"{feature}: {', '.join(names)} have a std below {RESOLUTION:g} (their "
            "resolution in m / rad), so a policy normalizing them by it sees a 1 mm or 1 mrad change as "
            "10 or more std; GF-VLA floors them itself (--policy.input_std_floor), for other policies "
            "train on the view 'gfvla guard-stats DATA --out VIEW' writes",
            key=f"spread:{feature}",
        )


def _check_language(info: dict, tables: dict[str, pa.Table], rep: FindingLog) -> None:
    from lerobot.datasets.language import (
        EVENT_ONLY_STYLES,
        LANGUAGE_EVENTS,
        LANGUAGE_PERSISTENT,
        PERSISTENT_STYLES,
        validate_camera_field,
    )

    feats = info["features"]
    fps = info["fps"]
    for rel, table in tables.items():
        if LANGUAGE_PERSISTENT in feats and LANGUAGE_PERSISTENT in table.column_names:
            ep = table.column("episode_index").to_pylist()
            rows = table.column(LANGUAGE_PERSISTENT).to_pylist()
            lengths = defaultdict(int)
            for e in ep:
                lengths[e] += 1
            first: dict[int, list] = {}
            for e, r in zip(ep, rows):
                if e not in first:
                    first[e] = r
                    for row in r or []:
                        _check_language_row(
                            rel, e, row, PERSISTENT_STYLES, (lengths[e] - 1) / fps, rep, validate_camera_field
                        )
                elif r != first[e]:
                    rep.error(
                        rel,
                        f"episode {e}: language_persistent differs between frames; it must be the same "
                        "list on every frame of an episode",
                        key="lang_const",
                    )
        if LANGUAGE_EVENTS in feats and LANGUAGE_EVENTS in table.column_names:
            ep = table.column("episode_index").to_pylist()
            for e, r in zip(ep, table.column(LANGUAGE_EVENTS).to_pylist()):
                for row in r or []:
                    _check_language_row(
                        rel, e, row, EVENT_ONLY_STYLES | {None}, None, rep, validate_camera_field
                    )


def _check_language_row(rel, e, row, styles, max_t, rep: FindingLog, validate_camera_field) -> None:
    style = row.get("style")
    if style not in styles:
        rep.error(
            rel, f"episode {e}: language row style {style!r} does not belong in this column", key="lang"
        )
    if not row.get("role"):
        rep.error(rel, f"episode {e}: language row without a role", key="lang")
    if row.get("content") is None and not row.get("tool_calls"):
        rep.error(rel, f"episode {e}: language row with neither content nor tool_calls", key="lang")
    try:
        # "" counts as null: gfvla writes it so that torch's default_collate (lerobot-dataset-viz) accepts the rows
        validate_camera_field(style, row.get("camera") or None)
    except ValueError as exc:
        rep.error(rel, f"episode {e}: {exc}", key="lang")
    if max_t is not None:
        t = row.get("timestamp")
        if t is None or not (-TIMESTAMP_TOLERANCE_S <= t <= max_t + TIMESTAMP_TOLERANCE_S):
            rep.error(
                rel,
                f"episode {e}: language row timestamp {t} is outside the episode (0..{max_t:.3f} s)",
                key="lang",
            )


# ------------------------------------------------------------------------------------------------------------


VALIDATION_LEVELS = ("full", "quick")


def validate_dataset(
    root: str | Path, check_videos: bool = True, level: str = "full", deep: bool = False
) -> list[Finding]:
    """All findings for the dataset at `root` (empty when it is sound).

    level "full" checks everything; "quick" (what `gfvla convert` runs on its output, whose frames the writer
    built) skips reading gf.scene_graph against its JSON Schema and reading fixed-size vector columns (their
    width is in the parquet schema); every metadata, bookkeeping, constant, index and episode-column check
    remains. Videos (`check_videos`): the codec of every file against info.json, and the first and last frame
    of every episode's span decoded; `deep` decodes every frame instead."""
    if level not in VALIDATION_LEVELS:
        raise GfvlaError(f"validation level {level!r}: use one of {VALIDATION_LEVELS}")
    quick = level == "quick"
    root = Path(root)
    if not root.is_dir():
        raise GfvlaError(f"{root}: no such dataset directory; pass the folder that holds meta/info.json")
    rep = FindingLog()
    info = _check_info(root, rep)
    if info is None:
        return rep.findings
    _check_tasks(root, info, rep)
    _check_stats(root, info, rep)
    eps = _load_episodes(root, info, rep)
    if eps is None:
        return rep.findings
    tables = _check_data(root, info, eps, rep, quick=quick)
    if check_videos:
        from gfvla_conversion.check.validate_videos import check_decoding

        _check_videos(root, info, eps, rep)
        check_decoding(root, info, eps, rep, deep=deep)
    if not quick:
        from gfvla_conversion.check.validate_values import check_values

        for rel, table in tables.items():
            check_values(rel, info, table, rep)
    _check_language(info, tables, rep)
    check_gfvla(info, eps, tables, rep, quick=quick)
    return rep.findings


def has_errors(findings: list[Finding]) -> bool:
    return any(f.severity == "error" for f in findings)
