"""Evaluation metrics: the GF-VLA paper's (GRA, TSA, PC, OA, VC, GSR/PSR, 6DPE, TSR, PTR) and the
action-segmentation standards (frame accuracy, F1@k, edit score) as in MS-TCN's `eval.py`.

Conventions pinned here (each one has a test):
- Scores are fractions in [0, 1], except `edit_score`, which is on MS-TCN's 0-100 scale. MS-TCN prints F1 x 100;
  multiply `f1_from_counts` by 100 to compare with published tables.
- Frame-label segments (`segments_from_labels`) follow MS-TCN: a segment starts where the label changes and its
  `end` is the *exclusive* frame index of the next change; the last segment ends at `len(labels)`. (ASRF closes
  the last segment one frame earlier; we do not.) Background labels are dropped after splitting, so
  `A A bg A` is two `A` segments.
- Degenerate cases that MS-TCN leaves as 0/0 or a crash: nothing to find and nothing predicted gives a perfect
  score (F1 1.0, edit 100, TSA 1.0); truth without segments but predictions with some gives all false positives.
- Rates over events or episodes (GSR, PSR, TSR, PTR) are None when there is nothing to count, never NaN.
  Metrics defined as "fraction of the truth" (GRA, PC, VC, frame accuracy) raise `GfvlaError` on empty truth.
- Time tolerances compare with a 1e-9 s slack so that, e.g., 1.8 - 1.3 counts as within 0.5 s.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import kendalltau

from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import GRA_POSITION_TOLERANCE_M, SceneGraph, graphs_equal

# A time segment: (start_s, end_s, label); label is any hashable, e.g. "pick red_cube with left".
Segment = tuple[float, float, Hashable]

TSA_TOLERANCE_S = 0.5
F1_OVERLAPS: tuple[float, ...] = (0.10, 0.25, 0.50)
DEFAULT_BACKGROUND: tuple[Hashable, ...] = ("background",)
_TIME_SLACK_S = 1e-9  # absorbs float rounding in |start diff| <= tol


# ------------------------------------------------------------------------------------------------------------
# GRA: graph accuracy.


def _by_frame(graphs: Sequence[SceneGraph], name: str) -> dict[int, SceneGraph]:
    out: dict[int, SceneGraph] = {}
    for g in graphs:
        if g.frame_index in out:
            raise GfvlaError(f"{name}: frame_index {g.frame_index} appears twice; pass one graph per frame")
        out[g.frame_index] = g
    return out


def graph_accuracy(
    pred: Sequence[SceneGraph],
    truth: Sequence[SceneGraph],
    position_tol_m: float = GRA_POSITION_TOLERANCE_M,
    time_tol_frames: int = 0,
) -> float:
    """GRA: fraction of truth frames whose predicted graph (same `frame_index`) `graphs_equal` the truth one.

    A truth frame with no predicted graph counts as wrong; predicted frames absent from the truth are ignored.

    `time_tol_frames` = k > 0 forgives boundary blur edge by edge: frame t is correct when its nodes match (as
    in `graphs_equal`) and every predicted edge at t is a truth edge somewhere in frames [t-k, t+k], and every
    truth edge at t is a predicted edge somewhere in [t-k, t+k]. A 1 s centred window blurs each transition by
    up to half its length, so `gfvla` reports GRA with k = half the window (see docs/engine.md, "Accuracy").
    """
    t = _by_frame(truth, "truth graphs")
    if not t:
        raise GfvlaError("truth graphs: empty; GRA needs at least one ground-truth frame")
    p = _by_frame(pred, "predicted graphs")
    if time_tol_frames < 0:
        raise GfvlaError(f"time_tol_frames={time_tol_frames}: must be >= 0")
    if time_tol_frames == 0:
        correct = sum(1 for i, g in t.items() if i in p and graphs_equal(p[i], g, position_tol_m))
        return correct / len(t)
    k = time_tol_frames
    edges_t = {i: g.edge_set() for i, g in t.items()}
    edges_p = {i: g.edge_set() for i, g in p.items()}

    def near(edges: dict[int, set], i: int) -> set:
        out: set = set()
        for j in range(i - k, i + k + 1):
            out |= edges.get(j, set())
        return out

    correct = 0
    for i, g in t.items():
        if i not in p:
            continue
        pg = p[i]
        if not graphs_equal(
            SceneGraph(pg.frame_index, pg.timestamp, pg.nodes, []),
            SceneGraph(g.frame_index, g.timestamp, g.nodes, []),
            position_tol_m,
        ):
            continue
        if edges_p[i] <= near(edges_t, i) and edges_t[i] <= near(edges_p, i):
            correct += 1
    return correct / len(t)


def edge_accuracy(pred: Sequence[SceneGraph], truth: Sequence[SceneGraph]) -> float:
    """Mean over truth frames of the Jaccard index of directed typed edge sets, |P & T| / |P | T|.

    Two empty edge sets score 1; a truth frame with no predicted graph scores 0. Poses are not compared.
    """
    t = _by_frame(truth, "truth graphs")
    if not t:
        raise GfvlaError("truth graphs: empty; edge accuracy needs at least one ground-truth frame")
    p = _by_frame(pred, "predicted graphs")
    total = 0.0
    for i, g in t.items():
        if i not in p:
            continue
        pe, te = p[i].edge_set(), g.edge_set()
        union = pe | te
        total += 1.0 if not union else len(pe & te) / len(union)
    return total / len(t)


# ------------------------------------------------------------------------------------------------------------
# TSA: temporal segmentation accuracy on time segments.


@dataclass(frozen=True)
class TsaResult:
    matched: int
    n_truth: int
    n_pred: int
    tsa: float  # matched / max(n_truth, n_pred); 1.0 when both are empty


def _check_segments(segments: Sequence[Segment], name: str) -> list[tuple[float, float, Hashable]]:
    out = []
    for k, seg in enumerate(segments):
        if len(seg) != 3:
            raise GfvlaError(f"{name}[{k}]: expected (start_s, end_s, label), got {seg!r}")
        start, end, label = float(seg[0]), float(seg[1]), seg[2]
        if not (np.isfinite(start) and np.isfinite(end)) or end < start:
            raise GfvlaError(f"{name}[{k}]: needs finite start_s <= end_s, got {seg[0]!r}..{seg[1]!r}")
        out.append((start, end, label))
    # Time order; the index breaks ties so that equal segments keep their input order.
    return [s for _, s in sorted(enumerate(out), key=lambda kv: (kv[1][0], kv[1][1], kv[0]))]


def temporal_segmentation_accuracy(
    pred: Sequence[Segment], truth: Sequence[Segment], tol_s: float = TSA_TOLERANCE_S
) -> TsaResult:
    """TSA: a truth segment is matched by a not-yet-matched predicted segment with the same label whose start
    and end are each within `tol_s` of the truth's. Greedy one-to-one: truth segments in time order each take
    the earliest eligible prediction. TSA = matched / max(len(truth), len(pred)), so extra predicted segments
    (over-segmentation) lower the score as missed ones do.
    """
    t = _check_segments(truth, "truth segments")
    p = _check_segments(pred, "predicted segments")
    used = [False] * len(p)
    matched = 0
    lim = tol_s + _TIME_SLACK_S
    for ts, te, tl in t:
        for j, (ps, pe, pl) in enumerate(p):
            if not used[j] and pl == tl and abs(ps - ts) <= lim and abs(pe - te) <= lim:
                used[j] = True
                matched += 1
                break
    denom = max(len(t), len(p))
    return TsaResult(
        matched=matched, n_truth=len(t), n_pred=len(p), tsa=1.0 if denom == 0 else matched / denom
    )


# ------------------------------------------------------------------------------------------------------------
# Frame-label metrics: frame accuracy, MS-TCN segments, F1@k, edit score.


def _as_list(labels: Sequence[Hashable] | np.ndarray) -> list:
    # numpy scalars -> Python values, so comparisons with the background tuple behave like MS-TCN's lists.
    return labels.tolist() if isinstance(labels, np.ndarray) else list(labels)


def _paired(pred, truth) -> tuple[list, list]:
    p, t = _as_list(pred), _as_list(truth)
    if len(p) != len(t):
        raise GfvlaError(
            f"frame labels: prediction has {len(p)} frames, truth {len(t)}; align them to the same frames"
        )
    return p, t


def frame_accuracy(
    pred_labels: Sequence[Hashable], truth_labels: Sequence[Hashable], ignore: Iterable[Hashable] = ()
) -> float:
    """Fraction of frames whose predicted label equals the truth (MS-TCN's "Acc", which counts background
    frames, divided by 100). Frames whose *truth* label is in `ignore` are left out."""
    p, t = _paired(pred_labels, truth_labels)
    skip = set(ignore)
    pairs = [(a, b) for a, b in zip(p, t) if b not in skip]
    if not pairs:
        raise GfvlaError(
            "frame labels: no frames to score (empty, or all ignored); pass non-empty label arrays"
        )
    return sum(a == b for a, b in pairs) / len(pairs)


@dataclass(frozen=True)
class LabelSegment:
    """A run of equal frame labels: frames start .. end-1 (end exclusive, MS-TCN's convention)."""

    label: Hashable
    start: int
    end: int


def segments_from_labels(
    labels: Sequence[Hashable], background: Iterable[Hashable] = DEFAULT_BACKGROUND
) -> list[LabelSegment]:
    """Split a frame-label array at label changes and drop runs whose label is in `background`."""
    lab = _as_list(labels)
    bg = set(background)
    out = []
    start = 0
    for i in range(1, len(lab) + 1):
        if i == len(lab) or lab[i] != lab[start]:
            if lab[start] not in bg:
                out.append(LabelSegment(lab[start], start, i))
            start = i
    return out


def labels_to_time_segments(
    labels: Sequence[Hashable], fps: float, background: Iterable[Hashable] = DEFAULT_BACKGROUND
) -> list[Segment]:
    """Frame labels -> TSA segments (start / fps, end / fps, label), end exclusive as in `segments_from_labels`."""
    if not fps > 0:
        raise GfvlaError(f"fps: must be positive, got {fps!r}")
    return [(s.start / fps, s.end / fps, s.label) for s in segments_from_labels(labels, background)]


@dataclass(frozen=True)
class SegmentCounts:
    """Segment-level true positives, false positives and false negatives at one IoU threshold; sum them over
    videos with `+` or `sum_counts` (MS-TCN sums before computing F1)."""

    tp: int
    fp: int
    fn: int

    def __add__(self, other: SegmentCounts) -> SegmentCounts:
        return SegmentCounts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)


def segment_counts(
    pred_labels: Sequence[Hashable],
    truth_labels: Sequence[Hashable],
    overlap: float,
    background: Iterable[Hashable] = DEFAULT_BACKGROUND,
) -> SegmentCounts:
    """MS-TCN's `f_score`: each predicted segment, in order, picks the truth segment with the highest IoU
    among those of the same label (first on ties; other labels score 0, disjoint same-label ones negative). It
    is a TP if that IoU >= `overlap` and the truth segment is not yet hit, else a FP, even when another truth
    segment would have qualified. FN = truth segments never hit."""
    # overlap 0 would let a label mismatch (IoU 0) count as a hit in MS-TCN's rule, so it is refused.
    if not 0.0 < overlap <= 1.0:
        raise GfvlaError(f"overlap: IoU threshold must be in (0, 1], got {overlap!r}")
    p_lab, t_lab = _paired(pred_labels, truth_labels)
    bg = tuple(background)
    ps, ts = segments_from_labels(p_lab, bg), segments_from_labels(t_lab, bg)
    if not ts:
        return SegmentCounts(tp=0, fp=len(ps), fn=0)  # MS-TCN would crash on argmax of an empty array here
    t_start = np.array([s.start for s in ts], dtype=np.float64)
    t_end = np.array([s.end for s in ts], dtype=np.float64)
    hits = np.zeros(len(ts), dtype=bool)
    tp = fp = 0
    for s in ps:
        inter = np.minimum(s.end, t_end) - np.maximum(s.start, t_start)
        union = np.maximum(s.end, t_end) - np.minimum(s.start, t_start)
        iou = inter / union * np.array([s.label == y.label for y in ts])
        k = int(np.argmax(iou))
        if iou[k] >= overlap and not hits[k]:
            tp += 1
            hits[k] = True
        else:
            fp += 1
    return SegmentCounts(tp=tp, fp=fp, fn=int(len(ts) - hits.sum()))


def sum_counts(counts: Iterable[SegmentCounts]) -> SegmentCounts:
    return sum(counts, SegmentCounts(0, 0, 0))


def f1_from_counts(c: SegmentCounts) -> float:
    """F1 = 2PR / (P + R) = 2TP / (2TP + FP + FN), in [0, 1]. Zero TP gives 0 (MS-TCN's nan_to_num); all three
    counts zero (nothing to find, nothing predicted) gives 1."""
    denom = 2 * c.tp + c.fp + c.fn
    return 1.0 if denom == 0 else 2 * c.tp / denom


def f1_scores(
    pred_labels: Sequence[Hashable],
    truth_labels: Sequence[Hashable],
    overlaps: Sequence[float] = F1_OVERLAPS,
    background: Iterable[Hashable] = DEFAULT_BACKGROUND,
) -> dict[float, float]:
    """Per-video F1@k for each IoU threshold k in `overlaps`, as {k: F1 in [0, 1]}."""
    bg = tuple(background)
    return {k: f1_from_counts(segment_counts(pred_labels, truth_labels, k, bg)) for k in overlaps}


def f1_scores_over_videos(
    videos: Iterable[tuple[Sequence[Hashable], Sequence[Hashable]]],
    overlaps: Sequence[float] = F1_OVERLAPS,
    background: Iterable[Hashable] = DEFAULT_BACKGROUND,
) -> dict[float, float]:
    """Dataset F1@k as MS-TCN reports it: TP/FP/FN summed over `(pred_labels, truth_labels)` videos, then F1."""
    bg = tuple(background)
    totals = {k: SegmentCounts(0, 0, 0) for k in overlaps}
    n = 0
    for pred, truth in videos:
        n += 1
        for k in overlaps:
            totals[k] = totals[k] + segment_counts(pred, truth, k, bg)
    if n == 0:
        raise GfvlaError("videos: empty; pass at least one (pred_labels, truth_labels) pair")
    return {k: f1_from_counts(c) for k, c in totals.items()}


def levenshtein(a: Sequence[Hashable], b: Sequence[Hashable]) -> int:
    """Edit distance with unit insertion, deletion and substitution costs."""
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(prev[j - 1] if x == y else 1 + min(prev[j], cur[j - 1], prev[j - 1]))
        prev = cur
    return prev[-1]


def edit_score(
    pred_labels: Sequence[Hashable],
    truth_labels: Sequence[Hashable],
    background: Iterable[Hashable] = DEFAULT_BACKGROUND,
) -> float:
    """MS-TCN's segmental edit score, in [0, 100]: (1 - levenshtein(P, Y) / max(|P|, |Y|)) * 100 over the
    segment label sequences. MS-TCN averages it per video; both empty gives 100 (MS-TCN: 0/0)."""
    p_lab, t_lab = _paired(pred_labels, truth_labels)
    bg = tuple(background)
    p = [s.label for s in segments_from_labels(p_lab, bg)]
    y = [s.label for s in segments_from_labels(t_lab, bg)]
    n = max(len(p), len(y))
    return 100.0 if n == 0 else (1.0 - levenshtein(p, y) / n) * 100.0


# ------------------------------------------------------------------------------------------------------------
# Plans: PC, OA, VC.


def _occurrence_keys(steps: Sequence[Hashable]) -> list[tuple[Hashable, int]]:
    # The k-th occurrence of a step is its own item, so repeated steps match one-to-one in order.
    seen: Counter = Counter()
    out = []
    for s in steps:
        out.append((s, seen[s]))
        seen[s] += 1
    return out


def plan_coverage(pred_steps: Sequence[Hashable], truth_steps: Sequence[Hashable]) -> float:
    """PC: fraction of truth steps present in the prediction, as multisets (a step the truth has twice needs
    two predicted copies). Order is ignored; see `ordering_accuracy`."""
    if len(truth_steps) == 0:
        raise GfvlaError("truth_steps: empty; plan coverage needs at least one ground-truth step")
    pc, tc = Counter(pred_steps), Counter(truth_steps)
    return sum(min(n, pc[s]) for s, n in tc.items()) / len(truth_steps)


def ordering_accuracy(pred_steps: Sequence[Hashable], truth_steps: Sequence[Hashable]) -> float:
    """OA: Kendall tau between the positions of the matched steps in pred and in truth, mapped to [0, 1] as
    (tau + 1) / 2. Steps match as in `plan_coverage` (k-th occurrence to k-th occurrence); unmatched steps are
    left out. With fewer than 2 matched steps there is no order to get wrong and OA is 1.0."""
    p_pos = {key: i for i, key in enumerate(_occurrence_keys(pred_steps))}
    pairs = [(i, p_pos[key]) for i, key in enumerate(_occurrence_keys(truth_steps)) if key in p_pos]
    if len(pairs) < 2:
        return 1.0
    t_idx, p_idx = zip(*pairs)
    tau = kendalltau(t_idx, p_idx).statistic  # positions are distinct, so no ties and tau is defined
    return (float(tau) + 1.0) / 2.0


def _check_bools(values: Sequence[Any], name: str) -> list[bool]:
    out = []
    for k, v in enumerate(values):
        if not isinstance(v, (bool, np.bool_)):
            raise GfvlaError(f"{name}[{k}]: expected a bool, got {v!r}; pass True/False outcomes")
        out.append(bool(v))
    return out


def verification_correctness(predicted: Sequence[bool], observed: Sequence[bool]) -> float:
    """VC: fraction of steps whose predicted verification outcome equals the observed one (step i to step i)."""
    p, o = _check_bools(predicted, "predicted"), _check_bools(observed, "observed")
    if len(p) != len(o):
        raise GfvlaError(f"verification outcomes: {len(p)} predicted vs {len(o)} observed; pass one per step")
    if not p:
        raise GfvlaError("verification outcomes: empty; pass at least one step")
    return sum(a == b for a, b in zip(p, o)) / len(p)


# ------------------------------------------------------------------------------------------------------------
# Execution: GSR, PSR, TSR, PTR.

EVENT_KINDS: tuple[str, ...] = ("grasp", "place")


def _field(event: Any, name: str, k: int) -> Any:
    try:
        return event[name] if isinstance(event, Mapping) else getattr(event, name)
    except (KeyError, AttributeError):
        raise GfvlaError(
            f"events[{k}]: has no {name!r}; pass dicts or objects with 'kind' and 'success'"
        ) from None


def success_rate(events: Iterable[Any], kind: str) -> float | None:
    """Successes / attempts over events of `kind` ("grasp" or "place"); None when there is no attempt.

    Events are dicts or objects with `kind` in EVENT_KINDS and `success: bool`; any other kind raises."""
    if kind not in EVENT_KINDS:
        raise GfvlaError(f"kind: {kind!r} is not one of {EVENT_KINDS}")
    attempts = successes = 0
    for k, ev in enumerate(events):
        ev_kind = _field(ev, "kind", k)
        if ev_kind not in EVENT_KINDS:
            raise GfvlaError(
                f"events[{k}]: kind {ev_kind!r} is not one of {EVENT_KINDS}; filter other events out"
            )
        if ev_kind != kind:
            continue
        attempts += 1
        successes += _check_bools([_field(ev, "success", k)], f"events[{k}].success")[0]
    return None if attempts == 0 else successes / attempts


def grasp_success_rate(events: Iterable[Any]) -> float | None:
    """GSR: successful grasps / grasp attempts; None when there is no grasp attempt."""
    return success_rate(events, "grasp")


def place_success_rate(events: Iterable[Any]) -> float | None:
    """PSR: successful places / place attempts; None when there is no place attempt."""
    return success_rate(events, "place")


def task_success_rate(episode_successes: Sequence[bool]) -> float | None:
    """TSR: fraction of episodes that succeeded; None for no episodes."""
    s = _check_bools(episode_successes, "episode_successes")
    return None if not s else sum(s) / len(s)


@dataclass(frozen=True)
class Transferability:
    n_plans: int
    n_success: int
    ptr: float | None  # n_success / n_plans; None for no plans
    ratio_to_source: float | None  # ptr / source TSR; None when either is None or the source TSR is 0


def plan_transferability(
    target_successes: Sequence[bool], source_tsr: float | None = None
) -> Transferability:
    """PTR: fraction of plans, made in a source setting, that succeed when executed in a target setting
    (one bool per plan), and its ratio to the source setting's TSR (e.g.
    `task_success_rate(source_episodes)`), where 1.0 means no loss from the transfer."""
    s = _check_bools(target_successes, "target_successes")
    if source_tsr is not None and not 0.0 <= source_tsr <= 1.0:
        raise GfvlaError(f"source_tsr: must be a rate in [0, 1] or None, got {source_tsr!r}")
    ptr = None if not s else sum(s) / len(s)
    ratio = None if ptr is None or not source_tsr else ptr / source_tsr
    return Transferability(n_plans=len(s), n_success=sum(s), ptr=ptr, ratio_to_source=ratio)


# ------------------------------------------------------------------------------------------------------------
# 6DPE: 6-D pose error.

# Proper rotations about the object's own z axis that map the object onto itself. Only z symmetries: table-top
# blocks rest on a face, so a cube's other 20 symmetries (tipping it over) are not considered.
SYMMETRY_ORDERS: dict[str, int] = {"none": 1, "box": 2, "cube": 4}


@dataclass(frozen=True)
class PoseError:
    """6DPE = position_m + lam * rotation_rad. Floats for one pose, arrays of shape (N,) for (N, 6) input."""

    total: float | np.ndarray
    position_m: float | np.ndarray  # Euclidean distance of (x, y, z), metres
    rotation_rad: float | np.ndarray  # geodesic angle of R_true^-1 R_pred, in [0, pi]


def _poses(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1:] != (6,) or a.ndim not in (1, 2):
        raise GfvlaError(
            f"{name}: expected (x, y, z, roll, pitch, yaw) or an (N, 6) array, got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise GfvlaError(f"{name}: contains NaN or inf; drop masked poses before scoring")
    return a


def pose_error_6d(pred_pose: Any, true_pose: Any, lam: float = 0.1, symmetry: str = "none") -> PoseError:
    """6DPE between poses (x, y, z, roll, pitch, yaw): metres, radians; angles are scipy's extrinsic 'xyz'
    Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll). `lam` is in m/rad (0.1: 10 degrees weigh about 1.7 cm).

    `symmetry` ("none", "box": 180-degree, "cube": 90-degree about the object's z axis) takes the rotation
    error as the minimum over the true rotation composed with each symmetry rotation about its own z axis.
    """
    if symmetry not in SYMMETRY_ORDERS:
        raise GfvlaError(f"symmetry: {symmetry!r} is not one of {sorted(SYMMETRY_ORDERS)}")
    if not (np.isfinite(lam) and lam >= 0):
        raise GfvlaError(f"lam: must be a finite weight >= 0 (m/rad), got {lam!r}")
    p, t = _poses(pred_pose, "pred_pose"), _poses(true_pose, "true_pose")
    if p.shape != t.shape:
        raise GfvlaError(
            f"poses: pred shape {p.shape} vs true shape {t.shape}; pass the same number of poses"
        )
    single = p.ndim == 1
    p2, t2 = p.reshape(-1, 6), t.reshape(-1, 6)
    pos = np.linalg.norm(p2[:, :3] - t2[:, :3], axis=1)
    r_pred = Rotation.from_euler("xyz", p2[:, 3:])
    r_true = Rotation.from_euler("xyz", t2[:, 3:])
    n_sym = SYMMETRY_ORDERS[symmetry]
    rot = np.full(len(p2), np.inf)
    for k in range(n_sym):
        # Right-multiplying rotates about the object's own (body) z axis.
        sym = Rotation.from_euler("z", 2 * np.pi * k / n_sym)
        rot = np.minimum(rot, ((r_true * sym).inv() * r_pred).magnitude())
    total = pos + lam * rot
    if single:
        return PoseError(total=float(total[0]), position_m=float(pos[0]), rotation_rad=float(rot[0]))
    return PoseError(total=total, position_m=pos, rotation_rad=rot)
