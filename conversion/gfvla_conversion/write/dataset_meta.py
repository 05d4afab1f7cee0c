"""Patches to a finalized LeRobot dataset that LeRobot's writer has no API for, done the way LeRobot's own tools do.

* `write_frame_columns`: in one rewrite of each `data/*.parquet` (one row group per episode, atomic rename, as
  `lerobot-annotate` writes them), the `language_persistent` / `language_events` columns and the gfvla string
  columns kept out of `add_frame` (`EpisodeStrings`) and the engine's numeric columns, plus their info.json
  declarations; `write_episode_stats` adds the numeric columns' statistics where LeRobot keeps them (meta/episodes
  `stats/...` columns, meta/stats.json). `write_language_columns` is that rewrite with the language columns only.
* `write_episode_columns`: extra columns of `meta/episodes/*.parquet` (kept by merge, dropped by delete/split).
* `episode_columns_from_frames`: re-derive those columns from the per-frame `gf.*` constants
  (what `gfvla restore-meta` runs after `lerobot-edit-dataset delete_episodes / split`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gfvla_conversion.common import schema as S
from gfvla_dataset import DatasetFiles

# Explicit Arrow types, so every file (and every dataset later merged with it) has the same schema.
# `tool_calls` is a list of JSON strings: pa.json_() cannot be materialized from Python values.
PERSISTENT_ROW_TYPE = pa.struct(
    [
        ("role", pa.string()),
        ("content", pa.string()),
        ("style", pa.string()),
        ("timestamp", pa.float32()),
        ("camera", pa.string()),
        ("tool_calls", pa.list_(pa.string())),
    ]
)
EVENT_ROW_TYPE = pa.struct(
    [
        ("role", pa.string()),
        ("content", pa.string()),
        ("style", pa.string()),
        ("camera", pa.string()),
        ("tool_calls", pa.list_(pa.string())),
    ]
)


@dataclass
class EpisodeStrings:
    """One episode's string frame columns: `per_frame` holds one value per frame (in frame_index order),
    `constant` one value that every frame of the episode carries."""

    per_frame: dict[str, Sequence[str]] = field(default_factory=dict)
    constant: dict[str, str] = field(default_factory=dict)

    def columns(self) -> list[str]:
        return [*self.per_frame, *self.constant]


def _replace(path: Path, table: pa.Table, one_group_per_episode: bool) -> None:
    """Write `table` next to `path` and rename it into place, so a crash never leaves a half-written file."""
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode

    tmp = path.with_name(path.name + ".tmp")
    if one_group_per_episode:
        write_table_one_row_group_per_episode(table, tmp)
    else:
        pq.write_table(table, tmp)
    tmp.replace(path)


def _set_column(table: pa.Table, name: str, values: pa.Array) -> pa.Table:
    if name in table.column_names:
        return table.set_column(table.column_names.index(name), name, values)
    return table.append_column(name, values)


def _string_column(
    name: str, episodes: list[int], frames: list[int], strings: dict[int, EpisodeStrings], path: Path
) -> pa.Array:
    values: list[str] = []
    for e, f in zip(episodes, frames):
        s = strings.get(e)
        if s is None:
            raise ValueError(f"{path}: episode {e} has no value for {name}")
        if name in s.constant:
            values.append(s.constant[name])
        elif f < len(s.per_frame[name]):
            values.append(s.per_frame[name][f])
        else:
            raise ValueError(
                f"{path}: episode {e} has {len(s.per_frame[name])} values of {name}, no frame {f}"
            )
    return pa.array(values, type=pa.string())


def _ordered_features(info_features: dict, added: dict, declared: dict) -> dict:
    """info.json's features plus `added`, in `declared` order (info.json's own entries: LeRobot adds video
    info), then the rest (LeRobot's default columns) in info.json's order."""
    have = {**info_features, **added}
    out = {k: have[k] for k in declared if k in have}
    return {**out, **{k: v for k, v in info_features.items() if k not in out}}


def _in_feature_order(table: pa.Table, features: dict, added: dict) -> pa.Table:
    """`table` with its columns in `features` order (as LeRobot writes a data file: info.json's order without
    the videos) and the `huggingface` schema metadata (the HF features `datasets` reads back) extended by `added`."""
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    order = [k for k in features if k in table.column_names]
    order += [k for k in table.column_names if k not in order]
    table = table.select(order)
    meta = dict(table.schema.metadata or {})
    if added and b"huggingface" in meta:
        hf = json.loads(meta[b"huggingface"])
        known = hf.get("info", {}).get("features", {})
        extra = get_hf_features_from_features(added).to_dict()
        merged = {**known, **extra}
        hf.setdefault("info", {})["features"] = {k: merged[k] for k in order if k in merged}
        meta[b"huggingface"] = json.dumps(hf).encode()
        table = table.replace_schema_metadata(meta)
    return table


def _numeric_column(
    name: str,
    episodes: np.ndarray,
    frames: np.ndarray,
    numeric: dict[int, dict[str, np.ndarray]],
    arrow_type: pa.DataType,
    path: Path,
) -> pa.Array:
    """The values of `name` for the rows (episode, frame) of one data file, as an Arrow array of `arrow_type`
    (the type `datasets` gives the feature: a fixed-size list, or a scalar for a width-1 feature)."""
    some = next(iter(numeric.values()))[name]
    out = np.empty((len(episodes), *some.shape[1:]), some.dtype)
    for e in np.unique(episodes):
        at = np.flatnonzero(episodes == e)
        values = numeric.get(int(e), {}).get(name)
        if values is None:
            raise ValueError(f"{path}: episode {e} has no value for {name}")
        if frames[at].max() >= len(values):
            raise ValueError(
                f"{path}: episode {e} has {len(values)} values of {name}, no frame {frames[at].max()}"
            )
        out[at] = values[frames[at]]
    if pa.types.is_fixed_size_list(arrow_type):
        flat = pa.array(out.reshape(-1), type=arrow_type.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, type=arrow_type)
    return pa.array(out, type=arrow_type)


def write_frame_columns(
    root: Path,
    persistent: dict[int, list[dict]],
    strings: dict[int, EpisodeStrings] | None = None,
    declared: dict | None = None,
    numeric: dict[int, dict[str, np.ndarray]] | None = None,
) -> None:
    """One rewrite of every data file: each episode's persistent language rows broadcast over its frames
    (events stay empty) and, from `strings` and `numeric` (episode_index -> its values; `numeric`: feature ->
    one row per frame), the string and numeric columns `declared` declares (feature dicts as
    `schema.build_features` gives them; `declared` also fixes the column order). info.json declares them all.
    Each file is replaced atomically; info.json is written last. The numeric columns' statistics are
    `write_episode_stats`'."""
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.io_utils import load_info, write_info
    from lerobot.datasets.language import LANGUAGE_EVENTS, LANGUAGE_PERSISTENT, language_feature_info

    strings = strings or {}
    numeric = numeric or {}
    declared = declared or {}
    names = sorted({c for s in strings.values() for c in s.columns()})
    undeclared = [n for n in names if n not in declared or declared[n]["dtype"] != "string"]
    if undeclared:
        raise ValueError(f"string columns {undeclared} are not declared as strings")
    numeric_names = [k for k in declared if any(k in cols for cols in numeric.values())]
    undeclared = sorted({k for cols in numeric.values() for k in cols} - set(numeric_names))
    undeclared += [k for k in numeric_names if declared[k]["dtype"] in ("string", "image", "video")]
    if undeclared:
        raise ValueError(f"numeric columns {undeclared} are not declared as numbers")
    arrow_types = (
        {
            f.name: f.type
            for f in get_hf_features_from_features({k: declared[k] for k in numeric_names}).arrow_schema
        }
        if numeric_names
        else {}
    )
    info = load_info(root)
    added = {k: declared[k] for k in [*names, *numeric_names] if k not in info.features}
    features = {**_ordered_features(info.features, added, declared), **language_feature_info()}
    for path in DatasetFiles(root).data_files():
        table = pq.read_table(path)
        episodes = table.column("episode_index").to_pylist()
        frames = table.column("frame_index").to_pylist()
        for name in names:
            table = _set_column(table, name, _string_column(name, episodes, frames, strings, path))
        if numeric_names:
            ep_arr, fr_arr = np.asarray(episodes, np.int64), np.asarray(frames, np.int64)
            for name in numeric_names:
                table = _set_column(
                    table, name, _numeric_column(name, ep_arr, fr_arr, numeric, arrow_types[name], path)
                )
        rows = pa.array([persistent.get(e, []) for e in episodes], type=pa.list_(PERSISTENT_ROW_TYPE))
        events = pa.array([[] for _ in episodes], type=pa.list_(EVENT_ROW_TYPE))
        table = _set_column(table, LANGUAGE_PERSISTENT, rows)
        table = _set_column(table, LANGUAGE_EVENTS, events)
        if added:  # new columns go where `declared` puts them, as if LeRobot had written them
            table = _in_feature_order(table, features, added)
        _replace(path, table, one_group_per_episode=True)
    info.features = features
    write_info(info, root)


def _stats_in_feature_order(table: pa.Table, features: dict) -> pa.Table:
    """`table` (a meta/episodes file) with its `stats/<feature>/<stat>` columns where LeRobot puts them: where
    the first one was, numeric features in `features` order, then the videos; each feature's own columns in order."""
    names = table.column_names
    stats = [n for n in names if n.startswith("stats/")]
    if not stats:
        return table
    ordered_keys = [k for k, f in features.items() if f["dtype"] != "video"]
    ordered_keys += [k for k, f in features.items() if f["dtype"] == "video"]
    rank = {k: i for i, k in enumerate(ordered_keys)}
    stats.sort(key=lambda c: rank.get(c[len("stats/") :].rsplit("/", 1)[0], len(rank)))
    first = names.index(next(n for n in names if n.startswith("stats/")))
    rest = [n for n in names if not n.startswith("stats/")]
    return table.select(rest[:first] + stats + rest[first:])


def write_episode_stats(root: Path, episode_stats: dict[int, dict[str, dict[str, np.ndarray]]]) -> None:
    """Add the statistics of features written after `finalize` (`episode_stats`: episode_index -> feature ->
    stat -> array, as LeRobot's `compute_episode_stats` gives them) where LeRobot keeps them: the `stats/...`
    columns of meta/episodes (in LeRobot's column order and Arrow types) and meta/stats.json, aggregated
    episode after episode with LeRobot's `aggregate_stats` as its writer does."""
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import load_info, load_stats, write_stats

    if not episode_stats:
        return
    features = load_info(root).features
    keys = list(next(iter(episode_stats.values())))
    for path in DatasetFiles(root).episode_files():
        table = pq.read_table(path)
        episodes = table.column("episode_index").to_pylist()
        missing = [e for e in episodes if e not in episode_stats]
        if missing:
            raise ValueError(f"{path}: no statistics of {keys} for episodes {missing[:5]}")
        for key in keys:
            for stat in episode_stats[episodes[0]][key]:
                # LeRobot's metadata writer hands pyarrow `.tolist()` values and lets it infer the type
                values = [episode_stats[e][key][stat].tolist() for e in episodes]
                table = _set_column(table, f"stats/{key}/{stat}", pa.array(values))
        _replace(path, _stats_in_feature_order(table, features), one_group_per_episode=False)
    total = None
    for e in sorted(episode_stats):
        total = episode_stats[e] if total is None else aggregate_stats([total, episode_stats[e]])
    stats = load_stats(root) or {}
    write_stats({**stats, **total}, root)


def write_language_columns(root: Path, persistent: dict[int, list[dict]]) -> None:
    """Broadcast each episode's persistent rows over its frames; events stay empty. Declares both in info.json."""
    write_frame_columns(root, persistent)


def write_episode_columns(root: Path, columns: dict[int, dict]) -> None:
    """Set the `gf.*` columns of meta/episodes for the episodes in `columns` (episode_index -> {column:
    value}); episodes without an entry get nulls."""
    for path in DatasetFiles(root).episode_files():
        table = pq.read_table(path)
        episodes = table.column("episode_index").to_pylist()
        for name in S.EP_COLUMNS:
            values = [columns.get(e, {}).get(name) for e in episodes]
            table = _set_column(table, name, pa.array(values, type=_EP_TYPES[name]))
        _replace(path, table, one_group_per_episode=False)


_EP_TYPES = {
    "gf.schema": pa.string(),
    "gf.kind": pa.string(),
    "gf.source": pa.string(),
    "gf.source_sha256": pa.string(),
    "gf.perception": pa.string(),
    "gf.success": pa.bool_(),
    "gf.num_subtasks": pa.int64(),
    "gf.num_primitives": pa.int64(),
    "gf.plan": pa.string(),
}


def episode_columns(plan_json: str, segments_json: str, provenance_json: str) -> dict:
    """The meta/episodes columns of one episode, from its three per-frame constants."""
    prov = json.loads(provenance_json)
    seg = json.loads(segments_json)
    success = (prov.get("metadata") or {}).get("success")
    return {
        "gf.schema": prov.get("dataset_schema"),
        "gf.kind": prov.get("kind"),
        "gf.source": prov.get("source"),
        "gf.source_sha256": prov.get("source_sha256"),
        "gf.perception": prov.get("perception"),
        "gf.success": None if success is None else bool(success),
        "gf.num_subtasks": len(seg.get("subtasks", [])),
        "gf.num_primitives": len(seg.get("primitives", [])),
        "gf.plan": plan_json,
    }


def episode_columns_from_frames(root: Path) -> dict[int, dict]:
    """Read the first frame of every episode's per-frame constants back from data/*.parquet."""
    out: dict[int, dict] = {}
    cols = ["episode_index", *S.GF_EPISODE_CONSTANT]
    for path in DatasetFiles(root).data_files():
        table = pq.read_table(path, columns=cols)
        ep = table.column("episode_index").to_pylist()
        plan, seg, prov = (table.column(c).to_pylist() for c in S.GF_EPISODE_CONSTANT)
        for i, e in enumerate(ep):
            if e not in out:
                out[e] = episode_columns(plan[i], seg[i], prov[i])
    return out


def restore_episode_columns(root: Path) -> int:
    """Re-derive and write the meta/episodes gf.* columns from the frames; returns the number of episodes."""
    columns = episode_columns_from_frames(root)
    write_episode_columns(root, columns)
    return len(columns)
