"""Score a converted demo dataset against the ground truth its sources carry (`<demo>/ground_truth/`).

Per episode: the detection rate, median position error and the objects' median yaw error (folded by each
object's yaw symmetry, from the source's `objects.yaml` where it has one) of the perceived tracks (the poses in
the stored scene graphs against `ground_truth/tracks.parquet`), GRA of the stored graphs against
`ground_truth/graphs.jsonl`, TSA of the stored subtasks against `ground_truth/segments.json`, and PC/OA of the
stored plan against `ground_truth/plan.json`. Reads only the dataset's gf columns, the sources' ground-truth
files and object lists, so it scores what a user actually has on disk. `gfvla score DATASET` prints the table.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gfvla_conversion.common import schema as S
from gfvla_conversion.perception.perception_quality import detection_scores
from gfvla_data.config import EngineConfig
from gfvla_data.errors import GfvlaError
from gfvla_data.evaluation import boundary_shifts, compare, format_shift_table, merge_shifts, shift_summary
from gfvla_data.fileio import read_document
from gfvla_data.graphs import tracks_from_graphs
from gfvla_data.pipeline import analyze
from gfvla_data.plan import Plan
from gfvla_data.scene_graph import SceneGraph, read_graphs_jsonl
from gfvla_data.text_table import Column, render_table
from gfvla_data.tracks import read_tracks
from gfvla_dataset import DatasetFiles

GRA_TOLERANCE_S = 0.5  # half the default 1 s window, as `gfvla_data.evaluation.evaluate` forgives


@dataclass
class EpisodeQuality:
    episode_index: int
    source: str
    frames: int
    detection_rate: float  # fraction of the entity-frames with a pose, pooled over entities
    median_position_error_m: float  # over all detected entity-frames
    median_yaw_error_rad: float  # objects' detected frames, folded by each object's symmetry (objects.yaml)
    gra: float
    gra_exact: float
    tsa: float
    pc: float | None
    oa: float | None
    boundary_shifts: dict = field(default_factory=dict, repr=False)  # kind -> TransitionShifts (frames)

    def to_dict(self) -> dict:
        return dict(asdict(self), boundary_shifts=shift_summary(self.boundary_shifts))


def _episode_columns(root: Path) -> dict[int, dict]:
    cols = ["episode_index", "frame_index", "gf.scene_graph", "gf.segments", "gf.plan", "gf.provenance"]
    files = DatasetFiles(root).data_files()
    if not files:
        raise GfvlaError(f"{root}: no data/*.parquet; pass the root of a dataset written by 'gfvla convert'")
    out: dict[int, dict] = {}
    for f in files:
        try:
            t = pq.read_table(f, columns=cols)
        except (KeyError, ValueError) as exc:
            raise GfvlaError(
                f"{f}: lacks gfvla columns ({exc}); score a dataset written by 'gfvla convert demos'"
            ) from None
        ep, fr = t["episode_index"].to_pylist(), t["frame_index"].to_pylist()
        graphs, segs, plans, provs = (t[c].to_pylist() for c in cols[2:])
        for i in range(len(ep)):
            d = out.setdefault(
                ep[i], {"graphs": {}, "segments": segs[i], "plan": plans[i], "provenance": provs[i]}
            )
            d["graphs"][fr[i]] = graphs[i]
    return out


def score_dataset(
    root: str | Path, fps: float | None = None, engine: EngineConfig | None = None
) -> list[EpisodeQuality]:
    """Per episode, the stored graphs, subtasks and plan against the ground truth; with `engine`, those the
    engine gives with that config re-run on the tracks the stored graphs carry (the converted perception:
    e.g. the online engine on the same demos)."""
    root = Path(root)
    info = root / "meta" / "info.json"
    if not info.exists():
        raise GfvlaError(f"{root}: no meta/info.json; pass the root of a LeRobot dataset")
    meta = json.loads(info.read_text())
    fps = fps or float(meta["fps"])
    need = [S.GF_SCENE_GRAPH, S.GF_SEGMENTS, S.GF_PLAN, S.GF_PROVENANCE]
    missing = [k for k in need if k not in meta.get("features", {})]
    if missing:
        raise GfvlaError(
            f"{root}: has no {', '.join(missing)} column(s): not a gfvla dataset; score a dataset "
            "written by 'gfvla convert' (or add the columns with 'gfvla enrich')"
        )
    results = []
    for index, cols in sorted(_episode_columns(root).items()):
        prov = json.loads(cols["provenance"])
        source = Path(prov["source"])
        truth_dir = source / "ground_truth"
        if not truth_dir.is_dir():
            raise GfvlaError(
                f"episode {index}: its source {source} has no ground_truth/ folder; scoring needs "
                "recordings with ground truth (e.g. from 'gfvla sim record-demos')"
            )
        frames = [cols["graphs"][f] for f in sorted(cols["graphs"])]
        pred = [SceneGraph.from_json(g) for g in frames]
        truth = read_graphs_jsonl(truth_dir / "graphs.jsonl")
        gt_tracks = read_tracks(truth_dir / "tracks.parquet")
        det, err, yaw_err = _perception(pred, gt_tracks, _symmetries(source))
        seg = json.loads(cols["segments"])
        plan = Plan.from_dict(json.loads(cols["plan"]))
        if engine is not None:
            a = analyze(tracks_from_graphs(pred, fps, source=str(source)), engine)
            pred, seg, plan = list(a.graphs), a.segmentation.to_dict(), a.plan
        truth_seg = read_document(truth_dir / "segments.json", "json")
        plan_file = truth_dir / "plan.json"
        truth_plan = (
            Plan.from_dict(read_document(plan_file, "json"), where=str(plan_file)).step_keys()
            if plan_file.exists()
            else None
        )
        hands = [n.id for n in pred[0].nodes if n.kind == "hand"] if pred else []
        scores = compare(
            pred,
            seg["subtasks"],
            plan.step_keys(),
            truth,
            truth_seg["subtasks"],
            truth_plan,
            fps,
            len(pred),
            hands,
            int(round(GRA_TOLERANCE_S * fps)),
        )
        gra, gra_exact, tsa, pc, oa = scores.gra, scores.gra_exact, scores.tsa, scores.pc, scores.oa
        shifts = boundary_shifts(pred, truth, 2 * int(round(GRA_TOLERANCE_S * fps)))
        results.append(
            EpisodeQuality(
                index, str(source), len(pred), det, err, yaw_err, gra, gra_exact, tsa, pc, oa, shifts
            )
        )
    return results


def _symmetries(source: Path) -> dict[str, int]:
    """Each object's yaw symmetry order from the source's object list, where it has one (else none: 1)."""
    from gfvla_conversion.perception.objects import OBJECTS_FILE, read_objects

    path = source / OBJECTS_FILE
    return {o.entity: o.symmetry for o in read_objects(path).objects} if path.exists() else {}


def _perception(pred: list[SceneGraph], gt, symmetry: dict[str, int]) -> tuple[float, float, float]:
    """Detection rate and median position error of the graph nodes against the truth tracks (same frames),
    pooled over every entity-frame a graph holds a node for; the median yaw error of the objects' detected
    nodes, folded by each object's symmetry (a cube's yaw is known only modulo 90 degrees)."""
    names = gt.names
    graphs = [g for g in pred if 0 <= g.frame_index - int(gt.frame_index[0]) < gt.num_frames]
    counted = np.zeros((len(graphs), len(names)), bool)
    detected = np.zeros_like(counted)
    position = np.full((len(graphs), len(names), 3), np.nan)
    truth = np.zeros_like(position)
    yaw_errors = []
    for r, g in enumerate(graphs):
        t = g.frame_index - int(gt.frame_index[0])
        truth[r] = gt.position[t]
        for n in g.nodes:
            if n.id in names:
                e = names.index(n.id)
                counted[r, e], detected[r, e] = True, n.valid
                if n.valid:
                    position[r, e] = n.pose[:3]
                    if n.kind == "object":
                        period = 2 * np.pi / symmetry.get(n.id, 1)
                        d = (n.pose[5] - gt.orientation[t, e, 2] + period / 2) % period - period / 2
                        yaw_errors.append(abs(d))
    [score] = detection_scores(counted, detected, position, truth, per_entity=False)
    yaw = float(np.median(yaw_errors)) if yaw_errors else float("nan")
    return score.detection_rate, score.median_position_error_m, yaw


SCORE_COLUMNS = [
    Column("episode", ">", 7, gap=0),
    Column("frames", ">", 6, gap=1),
    Column("detect", ">", 7, gap=1),
    Column("pos err", ">", 8, gap=1),
    Column("yaw err", ">", 7, gap=1),
    Column("GRA", ">", 6, gap=1),
    Column("GRA ex", ">", 6, gap=1),
    Column("TSA", ">", 5, gap=1),
    Column("PC", ">", 5, gap=1),
    Column("OA", ">", 5, gap=1),
    Column("source"),
]


def print_table(rows: list[EpisodeQuality]) -> None:
    def fmt(v):
        return "n/a" if v is None else f"{v:.2f}"

    cells = [
        [
            str(r.episode_index),
            str(r.frames),
            f"{r.detection_rate:.1%}",
            f"{r.median_position_error_m * 1000:.1f}mm",
            f"{np.degrees(r.median_yaw_error_rad):.1f}deg",
            f"{r.gra:.3f}",
            f"{r.gra_exact:.3f}",
            f"{r.tsa:.2f}",
            fmt(r.pc),
            fmt(r.oa),
            Path(r.source).name,
        ]
        for r in rows
    ]
    if rows:
        cells.append(
            [
                "mean",
                str(sum(r.frames for r in rows)),
                f"{np.mean([r.detection_rate for r in rows]):.1%}",
                f"{np.nanmedian([r.median_position_error_m for r in rows]) * 1000:.1f}mm",
                f"{np.degrees(np.nanmedian([r.median_yaw_error_rad for r in rows])):.1f}deg",
                f"{np.mean([r.gra for r in rows]):.3f}",
                f"{np.mean([r.gra_exact for r in rows]):.3f}",
                f"{np.mean([r.tsa for r in rows]):.2f}",
            ]
        )
    print("\n".join(render_table(SCORE_COLUMNS, cells, rule="line", trim=True)))
    if rows:
        print("\nwhere frame-exact errors are: boundary shifts against the ground truth, all episodes")
        print(format_shift_table(merge_shifts([r.boundary_shifts for r in rows])))
