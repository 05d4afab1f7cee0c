"""The Hub dataset card of a gfvla dataset: what gfvla added, in words and in figures read from the dataset itself.

`read_card_facts(root)` reads a finalized LeRobot v3.0 dataset (info.json, tasks, and the per-frame gf.*
constants and codes of data/*.parquet, one file at a time); `card_description(facts)` renders the gfvla part
of the card as Markdown. The card itself is LeRobot's (`create_lerobot_dataset_card`, the template
`push_to_hub` uses): gfvla's text goes into its `dataset_description`, the paper and its BibTeX into `paper` /
`citation_bibtex`, and `gfvla` joins LeRobot's tags. A dataset without gfvla columns gets LeRobot's card plus
a line saying it has none.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import RELATIONS
from gfvla_data.text_table import render_table
from gfvla_dataset import DatasetFiles

GFVLA_TAGS = ("gfvla", "scene-graph", "information-theory", "behavior-tree")
PAPER = "[arXiv:2508.05342](https://arxiv.org/abs/2508.05342)"
PAPER_TITLE = (
    "Information-Theoretic Graph Fusion with Vision-Language-Action Model for Policy Reasoning and Dual "
    "Robotic Control"
)
CITATION_BIBTEX = """@misc{li2025gfvla,
  title         = {Information-Theoretic Graph Fusion with Vision-Language-Action Model for Policy Reasoning and Dual Robotic Control},
  author        = {Shunlei Li and Longsen Gao and Jin Wang and Chang Che and Xi Xiao and Jiuwen Cao and Yingbai Hu and Hamid Reza Karimi},
  year          = {2025},
  eprint        = {2508.05342},
  archivePrefix = {arXiv},
  primaryClass  = {cs.RO},
  url           = {https://arxiv.org/abs/2508.05342}
}"""
MAX_EPISODE_ROWS = 100  # the per-episode table stops here; the summaries above it cover every episode
RELATION_LABELS = {0: "none", 1: "coupled_motion", 2: "docked", 3: "e_oo", 4: "t_oo"}

# (units, meaning) of every column gfvla writes or relies on; docs/dataset_schema.md says the same at length.
COLUMN_DOCS: dict[str, tuple[str, str]] = {
    S.STATE: (
        "m, rad, gripper 0..1",
        "per arm (left first) x, y, z, roll, pitch, yaw, gripper (1 = open); demos: the hands' poses",
    ),
    S.ACTION: (
        "m, rad, gripper 0..1",
        "same layout as the state: the commanded target (trials) or the next frame's state (demos)",
    ),
    S.ENV_STATE: (
        "m, rad",
        "per object x, y, z, roll, pitch, yaw (world/table frame); a masked object reads 0, "
        "its validity is in observation.scene_graph",
    ),
    S.GRAPH_ENCODING: (
        "mixed (see layout)",
        "the frame's scene graph as a fixed-size float vector: per entity "
        "pose, validity and kind, then one adjacency matrix per relation",
    ),
    S.GF_SCENE_GRAPH: (
        "JSON",
        "the frame's scene graph (schema gfvla.scene_graph/1): nodes with poses, edges with "
        "relation and hand-object mutual information",
    ),
    S.GF_ENTROPY: (
        "nats",
        "per entity and axis: Shannon entropy of the quantized position over the sliding window",
    ),
    S.GF_MI: (
        "nats",
        "per hand-object pair: mutual information of their quantized positions, summed over axes",
    ),
    S.GF_HO_DISTANCE: ("m", "per hand-object pair: window-mean distance"),
    S.GF_OO_DISTANCE: (
        "m",
        "per object pair (full matrix, row-major, symmetric, diagonal 0): window-mean distance",
    ),
    S.GF_OO_DISTANCE_ENTROPY: (
        "nats",
        "per object pair: entropy of the quantized object-object distance over the window",
    ),
    S.GF_RELATION: (
        "codes",
        "per hand: ho_relation, ho_object, oo_relation, oo_object (codes and slots below)",
    ),
    S.GF_PRIMITIVE_INDEX: (
        "index",
        "per hand: the interaction primitive (into gf.segments.primitives) the frame is in; -1 outside any",
    ),
    S.GF_SUBTASK_INDEX: (
        "index",
        "per hand: the subtask (into gf.segments.subtasks) the frame is in; -1 outside any",
    ),
    S.GF_PLAN: (
        "JSON",
        "the episode's behaviour-tree plan (gfvla.plan/1: PickObjDual / PlaceObjDual steps with "
        "param, reason, verify), repeated on every frame",
    ),
    S.GF_SEGMENTS: (
        "JSON",
        "the episode's segmentation (gfvla.segments/1: primitives and subtasks with "
        "descriptions), repeated on every frame",
    ),
    S.GF_PROVENANCE: (
        "JSON",
        "source file and hash, converter and LeRobot versions, perception back-end, engine "
        "config, roster, alignment, detection rates, calibration, recorded metadata; repeated",
    ),
    "language_persistent": (
        "rows",
        "LeRobot language rows: style plan (t = 0), subtask (at each subtask's start), "
        "motion (at each primitive's start)",
    ),
    "language_events": ("rows", "LeRobot language events (empty)"),
    "timestamp": ("s", "frame_index / fps"),
    "frame_index": ("index", "frame within the episode"),
    "episode_index": ("index", "episode"),
    "index": ("index", "frame within the dataset"),
    "task_index": ("index", "into meta/tasks.parquet (the episode's instruction)"),
}
IMAGE_DOC = ("uint8 RGB", "camera stream")
DEPTH_DOC = ("mm (uint16 in, float out)", "depth stream through LeRobot's depth encoder")


def engine_option_docs() -> dict[str, tuple[str, str]]:
    """Units and meaning of each EngineConfig option, from the config's own attribute docstrings (first
    sentence) and the unit its name carries, so the card cannot drift from the engine."""
    import ast
    import inspect

    from gfvla_data.config import EngineConfig

    out: dict[str, tuple[str, str]] = {}
    body = ast.parse(inspect.getsource(EngineConfig)).body[0].body
    for node, nxt in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            name = node.target.id
            text = " ".join(nxt.value.value.split())
            first = text.split(". ")[0].rstrip(".")
            out[name] = (_option_unit(name), first)
    return out


def _option_unit(name: str) -> str:
    if name.endswith("_s"):
        return "s"
    if name.endswith("_m"):
        return "m"
    if name.endswith("_samples"):
        return "samples"
    if name == "mi_threshold":
        return "nats"
    return ""


@dataclass
class EpisodeFacts:
    """One episode as the card summarizes it (from its gf.provenance and gf.segments constants)."""

    index: int
    frames: int
    task: str
    provenance: dict | None = None
    num_subtasks: int | None = None
    num_primitives: int | None = None
    valid_fraction: dict[str, float] = field(
        default_factory=dict
    )  # entity -> frames with a pose in the graphs

    @property
    def success(self) -> bool | None:
        s = ((self.provenance or {}).get("metadata") or {}).get("success")
        return None if s is None else bool(s)


@dataclass
class CardFacts:
    """What the card states about a dataset, all read from the dataset's own files."""

    root: Path
    info: dict
    tasks: dict[int, str]
    episodes: list[EpisodeFacts]
    relation_frames: dict[str, Counter] = field(
        default_factory=dict
    )  # "<hand>.ho"/"<hand>.oo" -> code -> frames

    @property
    def features(self) -> dict:
        return self.info.get("features", {})

    @property
    def gf_columns(self) -> list[str]:
        return S.gf_feature_keys(self.features)

    @property
    def has_gfvla(self) -> bool:
        return bool(self.gf_columns)

    @property
    def roster(self) -> dict | None:
        for ep in self.episodes:
            if ep.provenance and ep.provenance.get("roster"):
                return ep.provenance["roster"]
        return None


def read_card_facts(root: str | Path) -> CardFacts:
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise GfvlaError(f"{root}: no meta/info.json; pass the root of a LeRobot v3.0 dataset")
    info = json.loads(info_path.read_text())
    tasks: dict[int, str] = {}
    tasks_path = root / "meta" / "tasks.parquet"
    if tasks_path.is_file():
        t = pq.read_table(tasks_path)
        name_col = "task" if "task" in t.column_names else t.schema.pandas_metadata["index_columns"][0]
        tasks = dict(zip(t.column("task_index").to_pylist(), t.column(name_col).to_pylist()))
    feats = info.get("features", {})
    gf = S.GF_PROVENANCE in feats
    episodes: dict[int, EpisodeFacts] = {}
    relation_frames: dict[str, Counter] = defaultdict(Counter)
    valid_counts: dict[int, np.ndarray] = {}
    hands: list[str] = []
    for path in DatasetFiles(root).data_files():
        cols = ["episode_index", "task_index"]
        if gf:
            cols += [S.GF_PROVENANCE, S.GF_SEGMENTS]
        names = pq.read_schema(path).names
        cols += [c for c in (S.GF_RELATION, S.GRAPH_ENCODING) if c in feats and c in names]
        table = pq.read_table(path, columns=cols)
        ep_col = table.column("episode_index").to_numpy()
        task_col = table.column("task_index").to_numpy()
        starts = np.flatnonzero(np.r_[True, ep_col[1:] != ep_col[:-1]])
        for s in starts:
            e = int(ep_col[s])
            if e not in episodes:
                ef = EpisodeFacts(index=e, frames=0, task=tasks.get(int(task_col[s]), ""))
                if gf:
                    ef.provenance = json.loads(table.column(S.GF_PROVENANCE)[int(s)].as_py())
                    seg = json.loads(table.column(S.GF_SEGMENTS)[int(s)].as_py())
                    ef.num_subtasks, ef.num_primitives = (
                        len(seg.get("subtasks", [])),
                        len(seg.get("primitives", [])),
                    )
                    if not hands:
                        hands = [h["name"] for h in ef.provenance.get("roster", {}).get("hands", [])]
                episodes[e] = ef
        counts = np.bincount(ep_col, minlength=int(ep_col.max()) + 1 if len(ep_col) else 0)
        for e in np.flatnonzero(counts):
            episodes[int(e)].frames += int(counts[e])
        if S.GF_RELATION in cols and hands:
            rel = _matrix(table, S.GF_RELATION).astype(np.int64)
            for h, name in enumerate(hands):
                relation_frames[f"{name}.ho"].update(Counter(rel[:, 4 * h].tolist()))
                relation_frames[f"{name}.oo"].update(Counter(rel[:, 4 * h + 2].tolist()))
        if S.GRAPH_ENCODING in cols:
            enc = _matrix(table, S.GRAPH_ENCODING)
            n_slots = _slots(int(feats[S.GRAPH_ENCODING]["shape"][0]))
            valid = enc[:, 5 : 8 * n_slots : 8] > 0.5  # the `valid` field of each entity slot
            for e in np.unique(ep_col):
                sel = ep_col == e
                valid_counts[int(e)] = valid_counts.get(int(e), 0) + valid[sel].sum(axis=0)
    facts = CardFacts(
        root=root,
        info=info,
        tasks=tasks,
        episodes=[episodes[k] for k in sorted(episodes)],
        relation_frames=dict(relation_frames),
    )
    roster = facts.roster
    if roster and valid_counts:
        names = [e["name"] for e in roster["hands"] + roster["objects"]]
        for ep in facts.episodes:
            present = set((ep.provenance or {}).get("entities") or names)
            counts = valid_counts.get(ep.index)
            if counts is None or not ep.frames:
                continue
            ep.valid_fraction = {n: float(counts[i]) / ep.frames for i, n in enumerate(names) if n in present}
    return facts


def _matrix(table, column: str) -> np.ndarray:
    """A vector column as a (rows, width) array; fixed-size lists and the variable-length lists that
    `lerobot-edit-dataset merge` writes alike."""
    import pyarrow.compute as pc

    flat = pc.list_flatten(table.column(column)).to_numpy(zero_copy_only=False)
    return flat.reshape(table.num_rows, -1)


def _slots(size: int) -> int:
    """N of a graph encoding of length 8N + 4N^2."""
    k = len(RELATIONS)
    n = int(round((-8 + (64 + 4 * k * size) ** 0.5) / (2 * k)))
    if 8 * n + k * n * n != size:
        raise GfvlaError(
            f"observation.scene_graph has length {size}, not 8N + {k}N^2 for any N; the dataset's "
            "graph encoding is damaged (gfvla validate names the rows)"
        )
    return n


# ------------------------------------------------------------------------------------------------------------
# Rendering.


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _code(s: str) -> str:
    return f"`{s}`"


def _names(names: list[str] | None, limit: int = 12) -> str:
    if not names:
        return ""
    shown = ", ".join(_code(n) for n in names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def column_doc(key: str) -> tuple[str, str] | None:
    if key in COLUMN_DOCS:
        return COLUMN_DOCS[key]
    if key.startswith(S.IMAGE_PREFIX):
        return DEPTH_DOC if key.endswith(S.DEPTH_SUFFIX) else IMAGE_DOC
    return None


BOOKKEEPING = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def _reaches_policy(key: str) -> str:
    if key in BOOKKEEPING:
        return "bookkeeping"
    return "yes" if key == S.ACTION or key.startswith("observation.") else "no"


def _markdown(headers: list[str], rows: list[list[str]]) -> list[str]:
    return render_table(headers, rows, style="markdown")


def columns_table(facts: CardFacts) -> list[str]:
    rows = []
    for key, feat in facts.features.items():
        doc = column_doc(key)
        units, meaning = doc if doc else ("", "(not written by gfvla)")
        names = feat.get("names") if isinstance(feat.get("names"), list) else None
        if key == S.GRAPH_ENCODING:
            layout = "see *Graph encoding*"
        elif feat.get("dtype") in ("video", "image"):
            layout = "height × width × channels"
        else:
            layout = _names(names)
        rows.append(
            [
                _code(key),
                str(feat.get("dtype")),
                str(tuple(feat.get("shape", ()))),
                _cell(units),
                _cell(meaning),
                _reaches_policy(key),
                layout,
            ]
        )
    return _markdown(
        ["column", "dtype", "shape", "units", "meaning", "reaches a policy", "layout (names)"], rows
    )


def roster_section(roster: dict) -> list[str]:
    ents = [(e, "hand") for e in roster["hands"]] + [(e, "object") for e in roster["objects"]]
    return _markdown(
        ["slot", "entity", "kind", "label"],
        [[str(i), _code(e["name"]), k, str(e.get("label", ""))] for i, (e, k) in enumerate(ents)],
    )


def encoding_section(facts: CardFacts) -> list[str]:
    feat = facts.features.get(S.GRAPH_ENCODING)
    if not feat:
        return []
    size = int(feat["shape"][0])
    n = _slots(size)
    names = feat.get("names") or []
    ids = (
        [names[8 * i].rsplit(".", 1)[0] for i in range(n)]
        if len(names) == size
        else [f"slot{i}" for i in range(n)]
    )
    rows = [
        [f"[{8 * i}, {8 * i + 8})", f"{_code(e)}: x, y, z (m), sin yaw, cos yaw, valid, is_hand, is_object"]
        for i, e in enumerate(ids)
    ]
    for r, rel in enumerate(RELATIONS):
        a = 8 * n + r * n * n
        rows.append(
            [
                f"[{a}, {a + n * n})",
                f"{_code(rel)} adjacency, {n}×{n} row-major (row = source slot, column = target slot), 0/1",
            ]
        )
    return [
        f"Length {size} = 8N + {len(RELATIONS)}N² with N = {n} entity slots (hands first, then objects; "
        "unused slots are padding).",
        "",
        *_markdown(["range", "content"], rows),
    ]


def engine_section(facts: CardFacts) -> list[str]:
    groups: dict[str, list[int]] = defaultdict(list)
    configs: dict[str, dict] = {}
    for ep in facts.episodes:
        cfg = (ep.provenance or {}).get("engine_config")
        if cfg is None:
            continue
        key = json.dumps(cfg, sort_keys=True)
        groups[key].append(ep.index)
        configs[key] = cfg
    lines: list[str] = []
    docs = engine_option_docs()
    for key, eps in groups.items():
        cfg = configs[key]
        if len(groups) > 1:
            lines += [f"Episodes {_ranges(eps)}:", ""]
        rows = [
            [_code(opt), _fmt(value), units, _cell(meaning)]
            for opt, value in cfg.items()
            for units, meaning in [docs.get(opt, ("", ""))]
        ]
        lines += [*_markdown(["option", "value", "units", "meaning"], rows), ""]
    return lines


def _ranges(indices: list[int]) -> str:
    out, start, prev = [], None, None
    for i in sorted(indices):
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    if start is not None:
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(out)


def perception_section(facts: CardFacts) -> list[str]:
    by_backend: dict[str, list[EpisodeFacts]] = defaultdict(list)
    for ep in facts.episodes:
        by_backend[str((ep.provenance or {}).get("perception", "unknown"))].append(ep)
    lines = _markdown(
        ["perception back-end", "episodes", "frames"],
        [
            [_code(be), str(len(eps)), str(sum(e.frames for e in eps))]
            for be, eps in sorted(by_backend.items())
        ],
    )
    lines += [
        "",
        "Detection rate per entity: *reported* is the perception back-end's own count (fraction of the "
        "source frames with a detection, mean over the episodes that report it); *valid in graphs* is the "
        "fraction of stored frames whose scene-graph node has a pose (mean over the episodes holding the "
        "entity).",
        "",
    ]
    rows = []
    roster = facts.roster or {"hands": [], "objects": []}
    for ent in roster["hands"] + roster["objects"]:
        name = ent["name"]
        reported = [
            float(r)
            for ep in facts.episodes
            if (r := ((ep.provenance or {}).get("detection_rate") or {}).get(name)) is not None
        ]
        valid = [ep.valid_fraction[name] for ep in facts.episodes if name in ep.valid_fraction]
        rep = f"{np.mean(reported):.1%} ({len(reported)} ep.)" if reported else "not reported"
        val = f"{np.mean(valid):.1%}" if valid else "n/a"
        rows.append([_code(name), rep, val, str(len(valid))])
    return lines + _markdown(["entity", "reported", "valid in graphs", "episodes holding it"], rows)


def relation_section(facts: CardFacts) -> list[str]:
    if not facts.relation_frames:
        return []
    rows = []
    for key in sorted(facts.relation_frames):
        counts = facts.relation_frames[key]
        total = sum(counts.values()) or 1
        hand, kind = key.rsplit(".", 1)
        cells = [f"{counts.get(c, 0) / total:.1%}" for c in sorted(RELATION_LABELS)]
        rows.append([f"{_code(hand)} ({kind.upper()})", *cells])
    return _markdown(["hand", *(RELATION_LABELS[c] for c in sorted(RELATION_LABELS))], rows)


def episodes_section(facts: CardFacts) -> list[str]:
    rows = []
    for ep in facts.episodes[:MAX_EPISODE_ROWS]:
        p = ep.provenance or {}
        det = p.get("detection_rate") or {}
        min_det = f"{min(det.values()):.1%}" if det else "—"
        success = "—" if ep.success is None else ("yes" if ep.success else "no")
        source = Path(str(p.get("source", ""))).name
        rows.append(
            [
                str(ep.index),
                str(ep.frames),
                str(p.get("kind", "")),
                _cell(source),
                str(p.get("source_sha256", ""))[:12],
                str(p.get("perception", "")),
                min_det,
                success,
                str(ep.num_subtasks),
                str(ep.num_primitives),
                _cell(ep.task),
            ]
        )
    lines = _markdown(
        [
            "episode",
            "frames",
            "kind",
            "source",
            "sha256",
            "perception",
            "min. detection",
            "success",
            "subtasks",
            "primitives",
            "task",
        ],
        rows,
    )
    if len(facts.episodes) > MAX_EPISODE_ROWS:
        lines.append(
            f"\n({len(facts.episodes) - MAX_EPISODE_ROWS} more episodes; every episode's full provenance "
            f"is its `{S.GF_PROVENANCE}` column and the `gf.*` columns of meta/episodes.)"
        )
    return lines


def overview_section(facts: CardFacts) -> list[str]:
    info, eps = facts.info, facts.episodes
    fps = info.get("fps")
    frames = sum(e.frames for e in eps)
    cams = [
        k[len(S.IMAGE_PREFIX) :]
        for k, f in facts.features.items()
        if k.startswith(S.IMAGE_PREFIX) and f.get("dtype") in ("video", "image")
    ]
    kinds = Counter(str((e.provenance or {}).get("kind", "unknown")) for e in eps)
    succ = [e.success for e in eps if e.success is not None]
    versions = sorted({str(((e.provenance or {}).get("converter") or {}).get("version")) for e in eps})
    lerobot = sorted({str((e.provenance or {}).get("lerobot")) for e in eps})
    lines = [
        f"- **Episodes:** {len(eps)} ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}); "
        f"**frames:** {frames} at {fps} fps ({frames / fps / 60 if fps else 0:.1f} min)",
        f"- **Robot type:** {_code(str(info.get('robot_type')))}; **format:** LeRobot "
        f"{info.get('codebase_version')}",
        f"- **Cameras:** {', '.join(_code(c) for c in cams) or 'none'}",
        f"- **Tasks:** {len(facts.tasks)}",
        f"- **Converter:** gfvla {', '.join(versions)} with LeRobot {', '.join(lerobot)}",
    ]
    if succ:
        lines.append(f"- **Recorded success:** {sum(succ)} of {len(succ)} episodes that record it")
    return lines


def tasks_section(facts: CardFacts) -> list[str]:
    per_task = Counter(e.task for e in facts.episodes)
    return _markdown(
        ["task_index", "task", "episodes"],
        [[str(i), _cell(t), str(per_task.get(t, 0))] for i, t in sorted(facts.tasks.items())],
    )


def usage_section(repo_id: str) -> list[str]:
    return [
        "```python",
        "from lerobot.datasets import LeRobotDataset",
        f'ds = LeRobotDataset("{repo_id}")          # downloads into LeRobot\'s cache (tag v3.0)',
        "item = ds[0]                                # tensors, gf.* strings and vectors, language rows",
        'ds.meta.episodes[0]["gf.plan"]              # the episode\'s plan (meta/episodes columns)',
        "```",
        "",
        "```bash",
        f"lerobot-train --dataset.repo_id={repo_id} --dataset.video_backend=pyav --policy.type=act ...",
        f"gfvla validate {repo_id}                   # LeRobot's invariants + the gfvla columns",
        f"gfvla view {repo_id} --episode 0           # rerun recording: cameras, 3D, scene graph, curves, "
        "plan",
        f"gfvla plot {repo_id} --episode 0 --out fig.png",
        "```",
        "",
        "`gfvla` is the toolkit that wrote the gf.* columns; a repo id is read at its `v3.0` tag by default "
        f"(`{repo_id}@<branch|tag|commit>` picks another revision), and `HF_HUB_OFFLINE=1` reads the cache "
        "only.",
    ]


def card_description(facts: CardFacts, repo_id: str) -> str:
    """The gfvla part of the card (Markdown), from `read_card_facts`."""
    out = [f"A LeRobot {facts.info.get('codebase_version')} dataset."]
    if not facts.has_gfvla:
        out += ["", "It has no gfvla columns (`gf.*`, `observation.scene_graph`)."]
        out += [
            "",
            "### Columns",
            "",
            *columns_table(facts),
            "",
            "### Using this dataset",
            "",
            *usage_section(repo_id),
        ]
        return "\n".join(out)
    out = [
        "A LeRobot v3.0 dataset enriched by **gfvla** with information-theoretic scene graphs after GF-VLA "
        f"(*{PAPER_TITLE}*, {PAPER}): from the 6D tracks of hands and objects gfvla computes windowed "
        "Shannon "
        "entropies and hand-object mutual information, labels every frame with the paper's interactions "
        "(Coupled-Motion, Docked, E-OO, T-OO), builds a scene graph per frame, segments each episode into "
        "subtasks and writes a behaviour-tree plan. Every figure below is read from this dataset's own files.",
        "",
        "### At a glance",
        "",
        *overview_section(facts),
        "",
        "### Columns",
        "",
        "Columns outside `observation.*` / `action` are stored and loadable but never reach a policy "
        "(LeRobot routes only `observation.*` and `action`). Undefined information (no valid sample in the "
        f"window, an entity absent from the episode) is `{S.UNDEFINED:g}`, never NaN.",
        "",
        *columns_table(facts),
    ]
    roster = facts.roster
    if roster:
        out += [
            "",
            "### Entity roster",
            "",
            "Every fixed-size vector uses this order (hands first, then objects); an episode may hold a "
            "subset, "
            "the others are padded.",
            "",
            *roster_section(roster),
        ]
    out += ["", "### Graph encoding (`observation.scene_graph`)", "", *encoding_section(facts)]
    out += [
        "",
        "### Relation codes (`gf.relation`)",
        "",
        "Per hand four integers: `ho_relation` and `oo_relation` are "
        + ", ".join(f"{c} {n}" for c, n in sorted(RELATION_LABELS.items()))
        + "; `ho_object` is the roster object slot (0 = first object) of the hand's object, `oo_object` the "
        "slot of the other object of its object-object relation; -1 = none.",
        "",
        "Share of frames per relation:",
        "",
        *relation_section(facts),
    ]
    out += ["", "### Engine configuration and thresholds", "", *engine_section(facts)]
    out += ["### Perception and detection", "", *perception_section(facts)]
    out += ["", "### Episodes (provenance)", "", *episodes_section(facts)]
    out += ["", "### Tasks", "", *tasks_section(facts)]
    out += [
        "",
        "### Language rows",
        "",
        "`language_persistent` holds, per episode, a `plan` row (t = 0, one numbered line per plan step), a "
        "`subtask` row at each subtask's start and a `motion` row at each primitive's start (role "
        '`assistant`, camera `""`). `lerobot-train` loads them but does not use them.',
    ]
    out += ["", "### Using this dataset", "", *usage_section(repo_id)]
    return "\n".join(out)


def card_kwargs(facts: CardFacts, repo_id: str) -> dict:
    """The keyword arguments of LeRobot's `create_lerobot_dataset_card` (and `push_to_hub(**card_kwargs)`)."""
    return {
        "dataset_description": card_description(facts, repo_id),
        "paper": PAPER,
        "citation_bibtex": CITATION_BIBTEX,
    }


def card_tags(extra: list[str] | tuple[str, ...] = ()) -> list[str]:
    """gfvla's tags, then the user's (LeRobot adds its own `LeRobot` tag in front)."""
    return list(dict.fromkeys([*GFVLA_TAGS, *extra]))


def build_card(
    root: str | Path,
    repo_id: str,
    *,
    tags: list[str] | tuple[str, ...] = (),
    license: str | None = "apache-2.0",
):
    """The whole card exactly as `push_to_hub` builds it from the same arguments (for a dry run or a test)."""
    from lerobot.datasets.utils import DatasetInfo, create_lerobot_dataset_card

    facts = read_card_facts(root)
    info = DatasetInfo.from_dict(facts.info)
    return create_lerobot_dataset_card(
        tags=card_tags(tags),
        dataset_info=info,
        license=license,
        repo_id=repo_id,
        **card_kwargs(facts, repo_id),
    )
