"""The gfvla side of `gfvla validate`: feature shapes against `schema.build_features` for the roster in
gf.provenance, every gf.scene_graph against its JSON Schema, per-episode constants (plan, segments,
provenance) present and constant, indices and relation codes in range (the engine's codes), and the
meta/episodes gf.* columns in step with the frames."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

from gfvla_conversion.check.validate_findings import MAX_FINDINGS_PER_CHECK, FindingLog, short_error
from gfvla_conversion.common import schema as S
from gfvla_conversion.write.dataset_meta import episode_columns
from gfvla_data.errors import GfvlaError
from gfvla_data.interactions import NONE as NO_RELATION
from gfvla_data.interactions import RELATION_NAMES

MAX_RELATION = max(RELATION_NAMES)  # gf.relation codes: NONE, then the engine's relations
# The fixed-size features whose width the roster decides.
VECTOR_COLUMNS = (
    S.ENV_STATE,
    S.GRAPH_ENCODING,
    S.GF_ENTROPY,
    S.GF_MI,
    S.GF_HO_DISTANCE,
    S.GF_OO_DISTANCE,
    S.GF_OO_DISTANCE_ENTROPY,
    S.GF_RELATION,
    S.GF_PRIMITIVE_INDEX,
    S.GF_SUBTASK_INDEX,
)


def check_gfvla(
    info: dict, eps: dict, tables: dict[str, pa.Table], rep: FindingLog, quick: bool = False
) -> None:
    import jsonschema

    from gfvla_data.plan import Plan
    from gfvla_data.scene_graph import SCHEMA_VERSION, load_schema

    feats = info["features"]
    need = list(S.GF_STRING_COLUMNS) + [S.GF_ENTROPY, S.GF_RELATION, S.GF_PRIMITIVE_INDEX, S.GF_SUBTASK_INDEX]
    missing = [k for k in need if k not in feats]
    if len(missing) == len(need):
        rep.warning(
            "meta/info.json", "no gf.* columns: not a gfvla dataset, only LeRobot's invariants were checked"
        )
        return
    if missing:
        rep.error("meta/info.json", f"gfvla features {missing} are missing ({S.DATASET_SCHEMA})")
        return
    validator = jsonschema.Draft202012Validator(load_schema())
    derived: dict[int, dict] = {}
    roster_checked = False
    for rel, table in tables.items():
        if any(
            k not in table.column_names for k in need if not (quick and k in (S.GF_SCENE_GRAPH, S.GF_ENTROPY))
        ):
            continue  # already reported as missing columns
        ep = table.column("episode_index").to_numpy()
        fi = table.column("frame_index").to_numpy()
        consts = {k: table.column(k).to_pylist() for k in S.GF_EPISODE_CONSTANT}
        # Per-episode constants: present, constant, parseable, the right schema.
        starts = {}
        for j, e in enumerate(ep):
            e = int(e)
            if e not in starts:
                starts[e] = j
            else:
                for k in S.GF_EPISODE_CONSTANT:
                    if consts[k][j] != consts[k][starts[e]]:
                        rep.error(
                            rel,
                            f"episode {e}: {k} differs between frames; it must be the episode's constant",
                            key="const",
                        )
        parsed: dict[int, dict] = {}
        for e, j in starts.items():
            try:
                plan, seg, prov = (json.loads(consts[k][j]) for k in S.GF_EPISODE_CONSTANT)
            except (TypeError, json.JSONDecodeError) as exc:
                rep.error(
                    rel,
                    f"episode {e}: plan/segments/provenance is not JSON ({short_error(exc)})",
                    key="const_json",
                )
                continue
            for what, d, want in (
                (S.GF_PLAN, plan, S.PLAN_SCHEMA),
                (S.GF_SEGMENTS, seg, S.SEGMENTS_SCHEMA),
                (S.GF_PROVENANCE, prov, S.PROVENANCE_SCHEMA),
            ):
                if not isinstance(d, dict) or d.get("schema") != want:
                    rep.error(rel, f"episode {e}: {what} is not a {want} object", key="const_schema")
            if isinstance(plan, dict) and plan.get("schema") == S.PLAN_SCHEMA:
                try:
                    Plan.from_dict(plan, where=f"episode {e}: {S.GF_PLAN}")
                except GfvlaError as exc:
                    rep.error(rel, str(exc), key="plan")
                except Exception as exc:  # a malformed plan can trip the parser anywhere
                    rep.error(
                        rel, f"episode {e}: {S.GF_PLAN} cannot be read ({short_error(exc)})", key="plan"
                    )
            parsed[e] = {"plan": plan, "seg": seg, "prov": prov}
            try:
                derived[e] = episode_columns(*(consts[k][j] for k in S.GF_EPISODE_CONSTANT))
            except Exception:
                pass
            if not roster_checked and isinstance(prov, dict) and "roster" in prov:
                roster_checked = True
                _check_widths(rel, feats, prov, rep)
        # Per-frame indices and relation codes in range.
        # LeRobot stores a shape-(1,) feature (one hand) as a scalar column, wider ones as lists: read both as (T, H).
        prim = _per_frame_vectors(table.column(S.GF_PRIMITIVE_INDEX), len(ep))
        sub = _per_frame_vectors(table.column(S.GF_SUBTASK_INDEX), len(ep))
        rel_codes = (
            np.array(table.column(S.GF_RELATION).to_pylist(), dtype=np.int64).reshape(len(ep), -1, 4)
            if len(ep)
            else np.zeros((0, 1, 4), np.int64)
        )
        n_obj = None
        for j, e in enumerate(ep):
            p = parsed.get(int(e))
            if p is None or not isinstance(p["seg"], dict):
                continue
            n_p, n_s = len(p["seg"].get("primitives", [])), len(p["seg"].get("subtasks", []))
            if any(not (-1 <= v < n_p) for v in prim[j]) or any(not (-1 <= v < n_s) for v in sub[j]):
                rep.error(
                    rel,
                    f"episode {e} frame {fi[j]}: gf.primitive_index / gf.subtask_index outside the "
                    f"episode's {n_p} primitives / {n_s} subtasks",
                    key="seg_index",
                )
            if n_obj is None and isinstance(p["prov"], dict):
                n_obj = len((p["prov"].get("roster") or {}).get("objects", []))
        if len(ep):
            codes_ok = (rel_codes[:, :, [0, 2]] >= NO_RELATION) & (rel_codes[:, :, [0, 2]] <= MAX_RELATION)
            slot_ok = rel_codes[:, :, [1, 3]] >= -1
            if n_obj is not None:
                slot_ok &= rel_codes[:, :, [1, 3]] < n_obj
            for j in np.flatnonzero(~(codes_ok.all(axis=(1, 2)) & slot_ok.all(axis=(1, 2))))[
                :MAX_FINDINGS_PER_CHECK
            ]:
                rep.error(
                    rel,
                    f"episode {ep[j]} frame {fi[j]}: gf.relation holds an unknown code or object slot",
                    key="relation",
                )
        # Scene graphs against the JSON Schema (the costly part: --quick skips it).
        for j, text in enumerate([] if quick else table.column(S.GF_SCENE_GRAPH).to_pylist()):
            try:
                g = json.loads(text)
            except (TypeError, json.JSONDecodeError) as exc:
                rep.error(
                    rel,
                    f"episode {ep[j]} frame {fi[j]}: gf.scene_graph is not JSON ({short_error(exc)})",
                    key="graph",
                )
                continue
            err = next(iter(validator.iter_errors(g)), None)
            if err is not None:
                at = "/".join(str(x) for x in err.absolute_path) or "<root>"
                rep.error(
                    rel,
                    f"episode {ep[j]} frame {fi[j]}: gf.scene_graph does not match {SCHEMA_VERSION} at "
                    f"{at}: {err.message[:120]}",
                    key="graph",
                )
                continue
            if g["frame_index"] != fi[j]:
                rep.error(
                    rel,
                    f"episode {ep[j]} frame {fi[j]}: gf.scene_graph says frame {g['frame_index']}",
                    key="graph",
                )
            ids = {n["id"] for n in g["nodes"]}
            dangling = [
                (x["source"], x["target"])
                for x in g["edges"]
                if x["source"] not in ids or x["target"] not in ids
            ]
            if dangling:
                rep.error(
                    rel,
                    f"episode {ep[j]} frame {fi[j]}: gf.scene_graph edges {dangling} name unknown nodes",
                    key="graph",
                )
    _check_episode_columns(eps, derived, rep)


def _per_frame_vectors(column: pa.ChunkedArray, rows: int) -> np.ndarray:
    """An int column as a (rows, width) array, whether stored as scalars (shape (1,)) or as lists."""
    values = column.to_pylist()
    return (
        np.array([v if isinstance(v, list) else [v] for v in values], dtype=np.int64).reshape(rows, -1)
        if rows
        else np.zeros((0, 1), np.int64)
    )


def _check_widths(rel: str, feats: dict, prov: dict, rep: FindingLog) -> None:
    """The fixed-size features' shapes against what `schema.build_features` gives for the roster in
    gf.provenance (planar when gf.entropy holds 2 axes per entity, else 3)."""
    try:
        roster = S.Roster.from_dict(prov["roster"])
    except (GfvlaError, KeyError, TypeError) as exc:
        rep.error(rel, f"gf.provenance roster cannot be read ({short_error(exc)})")
        return
    ent = feats.get(S.GF_ENTROPY, {}).get("shape", [0])[0]
    axes = ent // max(1, len(roster.entities))
    if axes not in (2, 3) or axes * len(roster.entities) != ent:
        rep.error(
            "meta/info.json",
            f"{S.GF_ENTROPY} has width {ent}, not 2 or 3 axes for the roster's "
            f"{len(roster.entities)} entities",
        )
        return
    expected = S.build_features(S.DatasetSpec(roster=roster, fps=1, cameras=(), planar=axes == 2))
    for key in VECTOR_COLUMNS:
        width = expected[key]["shape"]
        shape = feats.get(key, {}).get("shape")
        if shape is None:
            rep.error("meta/info.json", f"feature {key!r} is missing ({S.DATASET_SCHEMA})")
        elif list(shape) != list(width):
            rep.error(
                "meta/info.json", f"feature {key!r} has shape {list(shape)}, the roster implies {list(width)}"
            )


def _check_episode_columns(eps: dict, derived: dict[int, dict], rep: FindingLog) -> None:
    missing = [c for c in S.EP_COLUMNS if c not in eps]
    if missing:
        rep.warning(
            "meta/episodes",
            f"gfvla episode columns {missing} are missing (lerobot-edit-dataset "
            "delete_episodes/split drops them); re-apply them with 'gfvla restore-meta DATASET'",
        )
        return
    for i, e in enumerate(eps["episode_index"]):
        want = derived.get(int(e))
        if want is None:
            continue
        stale = [c for c in S.EP_COLUMNS if _norm(eps[c][i]) != _norm(want[c])]
        if stale:
            rep.error(
                "meta/episodes",
                f"episode {e}: columns {stale} disagree with the frames' gf.* constants; "
                "run 'gfvla restore-meta DATASET'",
                key="ep_cols",
            )


def _norm(v):
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return None
    return v.item() if isinstance(v, np.generic) else v
