"""Per-frame values against the schema (`docs/dataset_schema.md`): what policies normalize must be finite, and
information values are either the `-1` sentinel or non-negative.

* `observation.state`, `action`, `observation.environment_state` (any float vector LeRobot normalizes) and
  `observation.scene_graph`: finite in every frame (one NaN turns a policy's normalized input into NaN).
* `gf.entropy`, `gf.mi`, `gf.ho_distance`, `gf.oo_distance`, `gf.oo_distance_entropy`: finite, and either exactly
  `UNDEFINED` (-1) or >= 0 (entropies, MIs and distances are never negative).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import pyarrow as pa

from gfvla_conversion.common import schema as S

FINITE_COLUMNS = (S.STATE, S.ACTION, S.ENV_STATE, S.GRAPH_ENCODING)
INFORMATION_COLUMNS = (S.GF_ENTROPY, S.GF_MI, S.GF_HO_DISTANCE, S.GF_OO_DISTANCE, S.GF_OO_DISTANCE_ENTROPY)


class Reporter(Protocol):
    def error(self, path: str, message: str, key: str | None = None) -> None: ...


def column_matrix(column: pa.ChunkedArray) -> np.ndarray:
    """A numeric column (scalars, lists or fixed-size lists) as a float64 (rows, width) array."""
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if (
        pa.types.is_list(arr.type)
        or pa.types.is_large_list(arr.type)
        or pa.types.is_fixed_size_list(arr.type)
    ):
        flat = arr.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        return flat.reshape(len(arr), -1) if len(arr) else np.zeros((0, 1))
    return arr.to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, 1)


def check_values(rel: str, info: dict, table: pa.Table, rep: Reporter) -> None:
    """Errors for non-finite policy inputs and out-of-schema information values in one data file's table."""
    feats = info["features"]
    if "episode_index" not in table.column_names or "frame_index" not in table.column_names:
        return
    ep = table.column("episode_index").to_numpy()
    fi = table.column("frame_index").to_numpy()
    floats = [
        k
        for k, ft in feats.items()
        if k in table.column_names
        and str(ft.get("dtype", "")).startswith("float")
        and (k in FINITE_COLUMNS or k.startswith("observation."))
    ]
    for key in floats:
        if key in INFORMATION_COLUMNS:
            continue
        x = column_matrix(table.column(key))
        bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
        if len(bad):
            j = int(bad[0])
            col = int(np.flatnonzero(~np.isfinite(x[j]))[0])
            name = _name(feats[key], col)
            rep.error(
                rel,
                f"{key} is NaN/inf in {len(bad)} frame(s), first episode {ep[j]} frame {fi[j]} "
                f"({name}); policies normalize it, so the dataset would train on NaN: fix or drop those "
                "frames and reconvert",
                key=f"finite:{key}",
            )
    for key in INFORMATION_COLUMNS:
        if key not in table.column_names or key not in feats:
            continue
        x = column_matrix(table.column(key))
        ok = np.isfinite(x) & ((x >= 0) | (x == S.UNDEFINED))
        bad = np.flatnonzero(~ok.all(axis=1))
        if len(bad):
            j = int(bad[0])
            col = int(np.flatnonzero(~ok[j])[0])
            rep.error(
                rel,
                f"{key} holds {x[j, col]!r} in {len(bad)} frame(s), first episode {ep[j]} frame {fi[j]} "
                f"({_name(feats[key], col)}); the schema allows only values >= 0 or the undefined "
                f"sentinel {S.UNDEFINED:g}",
                key=f"info:{key}",
            )


def _name(feature: dict, col: int) -> str:
    names = feature.get("names")
    if isinstance(names, dict):  # LeRobot's {"motors": [...]} form
        names = next(iter(names.values()), None)
    if isinstance(names, list) and col < len(names) and isinstance(names[col], str):
        return names[col]
    return f"value {col}"
