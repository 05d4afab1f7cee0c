"""The paper's per-frame interaction state machine: hand-object (HO) then object-object (OO) relations.

Per hand h and frame t, with the window features of `InfoFeatures`:

HO (objects by increasing window-mean distance to the hand; the first positive stops the search):
  * the search ends at the first object farther than `ho_distance_m` (any HO ends when the hand leaves);
  * **Coupled-Motion** when MI > `mi_threshold` and, with `config.rigid_coupling`, the hand-object offset is rigid:
    its windowed entropy at most `config.rigid_ratio` times the object's own position entropy;
  * **Docked** only after Coupled-Motion with that object: at t-1 the hand was Coupled-Motion with it and the MI is
    now below the threshold and decreasing (or, with the rigid check, still above it but no longer rigid: the hand
    moves away from the block it carried), or at t-1 it was already Docked with it.
Handovers: a hand's Docked run with an object ends at the first frame another hand has Coupled-Motion with it.
OO (only when the hand has an HO relation; only between its manipulated object m and the other objects):
  * if m was E-OO with b at t-1 and b is still within `oo_distance_m`: **E-OO** again (sticky until separated);
  * otherwise the nearest b within `oo_distance_m`: **E-OO** when the hand is Docked, or during Coupled-Motion when
    the distance entropy is decreasing; otherwise **T-OO**;
  * with `config.eoo_partner_stays` (offline only), an E-OO run whose background object a hand moves after the run
    ends becomes T-OO: a block taken up later was waiting to be used, not what the placement was made against;
  * with `config.eoo_partner = "last_placed"`, an E-OO relates m to the block within `oo_distance_m` that a hand let
    go of most recently (its HO relation ended last), when there is one, instead of the nearest: a first pass finds
    the HO relations (which do not depend on OO), a second labels OO with the releases it found.

Pass-bys and approaches (`config.confirm_eoo_by_release`, offline only, i.e. centred windows):
  * the distance entropy also falls while a carried block brushes past another one (the closest point slows the
    distance down), so the literal rule calls that approach E-OO. A placement ends with the hand letting go near
    the other block; a pass-by ends with the blocks separating while the hand still carries. So an E-OO run is kept
    only if, during it or at the frame it ends, the hand is Docked with m or has let m go; otherwise the whole run
    becomes T-OO, which segmentation drops as non-essential;
  * conversely, a confirmed placement starts as T-OO (the distance entropy still rises while the block comes into
    range at speed); the T-OO run that leads, without a break, into a confirmed E-OO run of the same pair is the
    placement's approach and becomes E-OO too;
  * and its approach begins where the placement's partner came within `oo_distance_m` of the carried block for
    the last time, even while a block passed on the way was nearer (a crowded row): those frames become E-OO
    with the partner.
Causal (online) labelling cannot look ahead and keeps the literal rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gfvla_data.config import EngineConfig
from gfvla_data.features import InfoFeatures

NONE, COUPLED_MOTION, DOCKED, E_OO, T_OO = 0, 1, 2, 3, 4
RELATION_NAMES = {COUPLED_MOTION: "coupled_motion", DOCKED: "docked", E_OO: "e_oo", T_OO: "t_oo"}
RELATION_CODES = {name: code for code, name in RELATION_NAMES.items()}


@dataclass
class FrameLabels:
    """Interaction labels per frame and hand. Object slots index `objects` (entity indices); -1 = none."""

    hands: list[int]  # entity indices of the hands, in `InfoFeatures.hands` order
    objects: list[int]  # entity indices of the objects
    ho_relation: np.ndarray  # (T, H) int8: NONE | COUPLED_MOTION | DOCKED
    ho_object: np.ndarray  # (T, H) int16 slot into `objects`, -1 when NONE
    oo_relation: np.ndarray  # (T, H) int8: NONE | E_OO | T_OO
    oo_object: np.ndarray  # (T, H) int16 slot of the background object, -1 when NONE

    @property
    def num_frames(self) -> int:
        return int(self.ho_relation.shape[0])


def label_interactions(features: InfoFeatures, config: EngineConfig) -> FrameLabels:
    """Run the state machine over all frames and hands."""
    t_count = features.num_frames
    h_count, o_count = len(features.hands), len(features.objects)
    ho_rel = np.zeros((t_count, h_count), dtype=np.int8)
    ho_obj = np.full((t_count, h_count), -1, dtype=np.int16)
    oo_rel = np.zeros((t_count, h_count), dtype=np.int8)
    oo_obj = np.full((t_count, h_count), -1, dtype=np.int16)

    # NaN (no valid sample in the window) compares False everywhere: no interaction is claimed without data.
    d_ho = features.ho_distance
    mi = features.ho_mi
    mi_dec = features.ho_mi_decreasing
    d_oo = features.oo_distance
    oo_dec = features.oo_entropy_decreasing
    thr, d_th, d_oo_th = config.mi_threshold, config.ho_distance_m, config.oo_distance_m
    with np.errstate(invalid="ignore"):
        coupled = mi > thr
        if config.rigid_coupling and features.ho_offset_entropy is not None:
            own = features.entropy_total[:, features.objects][:, None, :]  # (T, 1, O)
            coupled &= features.ho_offset_entropy <= config.rigid_ratio * own

    with np.errstate(invalid="ignore"):
        order_ho = np.argsort(np.where(np.isfinite(d_ho), d_ho, np.inf), axis=2, kind="stable")  # (T, H, O)
    coupled = np.ascontiguousarray(coupled)
    no_release = np.full((1, o_count), -1, dtype=np.int64)
    _state_machine(
        d_ho,
        order_ho,
        coupled,
        mi,
        mi_dec,
        d_oo,
        oo_dec,
        thr,
        d_th,
        d_oo_th,
        no_release,
        False,
        ho_rel,
        ho_obj,
        oo_rel,
        oo_obj,
    )
    if config.eoo_partner == "last_placed" and o_count > 2:
        _state_machine(
            d_ho,
            order_ho,
            coupled,
            mi,
            mi_dec,
            d_oo,
            oo_dec,
            thr,
            d_th,
            d_oo_th,
            last_release(ho_rel, ho_obj, o_count),
            True,
            ho_rel,
            ho_obj,
            oo_rel,
            oo_obj,
        )

    labels = FrameLabels(
        hands=list(features.hands),
        objects=list(features.objects),
        ho_relation=ho_rel,
        ho_object=ho_obj,
        oo_relation=oo_rel,
        oo_object=oo_obj,
    )
    end_docked_at_handover(labels)
    if config.confirm_eoo_by_release and config.window_mode == "centered":
        demote_unconfirmed_eoo(labels)
        extend_eoo_over_final_approach(labels, d_oo, d_oo_th, features.window // 2)
    if config.eoo_partner_stays and config.window_mode == "centered":
        demote_eoo_with_partner_moved_later(labels)
    return labels


def last_release(ho_rel: np.ndarray, ho_obj: np.ndarray, o_count: int) -> np.ndarray:
    """(T, O) int64: per frame, the last frame (<= t) at which some hand's HO relation with each object ended,
    i.e. the hand let go of it and left; -1 before any."""
    t_count = ho_rel.shape[0]
    out = np.full((t_count, o_count), -1, dtype=np.int64)
    for k in range(ho_rel.shape[1]):
        key = np.where(ho_rel[:, k] != NONE, ho_obj[:, k].astype(np.int64), -1)
        for _s, e, m in runs_of(key):
            if m >= 0 and e < t_count:
                out[e, m] = max(out[e, m], e)
    return np.maximum.accumulate(out, axis=0)


@njit(cache=True)
def _state_machine(
    d_ho,
    order_ho,
    coupled,
    mi,
    mi_dec,
    d_oo,
    oo_dec,
    thr,
    d_th,
    d_oo_th,
    released,
    by_release,
    ho_rel,
    ho_obj,
    oo_rel,
    oo_obj,
):  # pragma: no cover - compiled
    """The per-hand, per-frame rules of the module docstring (compiled: one pass over T x H). With
    `by_release` (the second pass of "last_placed"), `released` is `last_release` of the first pass's HO
    labels and the E-OO partner is the most recently released block in range, when there is one."""
    t_count, h_count, o_count = d_ho.shape
    for h in range(h_count):
        prev_rel, prev_obj, prev_oo_rel, prev_oo_obj = NONE, -1, NONE, -1
        for t in range(t_count):
            rel, obj = NONE, -1
            for i in range(o_count):
                o = order_ho[t, h, i]
                if not d_ho[t, h, o] <= d_th:
                    break
                if coupled[t, h, o]:
                    rel, obj = COUPLED_MOTION, o
                    break
                m_io = mi[t, h, o]
                if prev_obj == o and (
                    prev_rel == DOCKED
                    or (prev_rel == COUPLED_MOTION and ((m_io < thr and mi_dec[t, h, o]) or m_io > thr))
                ):
                    rel, obj = DOCKED, o
                    break
            r_oo, b_oo = NONE, -1
            if rel != NONE:
                m = obj
                last, when = -1, -1  # "last_placed": the most recently released object in range
                if by_release:
                    for j in range(o_count):
                        if j != m and d_oo[t, m, j] <= d_oo_th and released[t, j] > when:
                            last, when = j, released[t, j]
                sticky = (
                    prev_oo_rel == E_OO
                    and prev_obj == m
                    and prev_oo_obj >= 0
                    and d_oo[t, m, prev_oo_obj] <= d_oo_th
                )
                if sticky and (last < 0 or released[t, prev_oo_obj] >= when):
                    r_oo, b_oo = E_OO, prev_oo_obj
                elif o_count > 1:
                    b, best = -1, np.inf
                    for j in range(o_count):  # the nearest other object (first on ties)
                        v = d_oo[t, m, j]
                        if j != m and np.isfinite(v) and v < best:
                            b, best = j, v
                    if b >= 0 and best <= d_oo_th:
                        r_oo, b_oo = (E_OO if (rel == DOCKED or oo_dec[t, m, b]) else T_OO), b
                        if last >= 0:  # E-OO only with it; meanwhile the nearest stays a T-OO neighbour
                            if rel == DOCKED or oo_dec[t, m, last]:
                                r_oo, b_oo = E_OO, last
                            else:
                                r_oo = T_OO
            ho_rel[t, h], ho_obj[t, h], oo_rel[t, h], oo_obj[t, h] = rel, obj, r_oo, b_oo
            prev_rel, prev_obj, prev_oo_rel, prev_oo_obj = rel, obj, r_oo, b_oo


def runs_of(keys: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end, key) for every maximal [start, end) run of equal consecutive values of a 1-D integer array."""
    keys = np.asarray(keys)
    if keys.size == 0:
        return []
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(keys) != 0) + 1, [len(keys)]])
    return [(int(s), int(e), int(keys[s])) for s, e in zip(bounds[:-1], bounds[1:])]


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where a 1-D boolean mask is True."""
    return [(s, e) for s, e, k in runs_of(np.asarray(mask, dtype=np.int8)) if k]


def end_docked_at_handover(labels: FrameLabels) -> None:
    """In place: a hand's Docked run with an object ends at the first frame another hand has Coupled-Motion
    with it (the block was handed over: the giver no longer holds it still), and with it that hand's OO relation."""
    h_count = len(labels.hands)
    if h_count < 2:
        return
    for k in range(h_count):
        rel, obj = labels.ho_relation[:, k], labels.ho_object[:, k]
        key = np.where(rel == DOCKED, obj.astype(np.int64), -1)
        for s, e, m in runs_of(key):
            if m < 0:
                continue
            moved = np.zeros(e - s, dtype=bool)
            for j in range(h_count):
                if j != k:
                    moved |= (labels.ho_relation[s:e, j] == COUPLED_MOTION) & (labels.ho_object[s:e, j] == m)
            if moved.any():
                cut = s + int(np.argmax(moved))
                rel[cut:e], obj[cut:e] = NONE, -1
                labels.oo_relation[cut:e, k], labels.oo_object[cut:e, k] = NONE, -1


def demote_unconfirmed_eoo(labels: FrameLabels) -> None:
    """Offline E-OO confirmation, in place (see the module docstring): unconfirmed E-OO runs become T-OO, and
    the T-OO approach that leads into a confirmed E-OO run of the same pair becomes E-OO."""
    t_count = labels.num_frames
    for h in range(len(labels.hands)):
        rel, obj = labels.oo_relation[:, h], labels.oo_object[:, h]
        ho_rel, ho_obj = labels.ho_relation[:, h], labels.ho_object[:, h]
        # A run is one relation of one (manipulated object, background object) pair on consecutive frames.
        key = np.where(rel != NONE, (rel.astype(np.int64) * 65536 + ho_obj) * 65536 + obj, -1)
        prev_start, prev_end, prev_key = 0, -1, -1
        for s, e, k in runs_of(key):
            if k >= 0 and rel[s] == E_OO:
                m = ho_obj[s]
                docked = np.any((ho_rel[s:e] == DOCKED) & (ho_obj[s:e] == m))
                released = e < t_count and ho_obj[e] != m
                if not (docked or released):
                    rel[s:e] = T_OO
                elif prev_end == s and prev_key == k - (E_OO - T_OO) * 65536 * 65536:
                    rel[prev_start:s] = E_OO  # the approach of this placement
            prev_start, prev_end, prev_key = s, e, k


def extend_eoo_over_final_approach(labels: FrameLabels, d_oo: np.ndarray, d_oo_th: float, reach: int) -> None:
    """Offline, in place: a confirmed placement (E-OO of m with b) begins where b came within `d_oo_th` of the
    carried m for the last time, even when another block was nearer then. The per-frame rule relates m to its
    nearest neighbour, so in a crowded row the approach was T-OO with a block passed on the way; the frames just
    before the run, while the same hand holds m and b stays in range, become E-OO with b. Only where that entry
    lies more than `reach` frames (half a window) before the run: nearer ones are the boundary refinement's,
    which places them on the instantaneous distance (`boundaries.py`)."""
    for h in range(len(labels.hands)):
        rel, obj = labels.oo_relation[:, h], labels.oo_object[:, h]
        ho_obj = labels.ho_object[:, h]
        key = np.where(rel == E_OO, ho_obj.astype(np.int64) * 65536 + obj, -1)
        for s, _, k in runs_of(key):
            if k < 0:
                continue
            m, b = int(ho_obj[s]), int(obj[s])
            t = s - 1
            while t >= 0 and ho_obj[t] == m and rel[t] != E_OO and d_oo[t, m, b] <= d_oo_th:
                t -= 1
            if s - (t + 1) > reach:
                rel[t + 1 : s], obj[t + 1 : s] = E_OO, b


def demote_eoo_with_partner_moved_later(labels: FrameLabels) -> None:
    """Offline, in place: an E-OO run whose background object some hand moves (Coupled-Motion) after the run
    ends becomes T-OO. A block that is taken up later was waiting to be used, not what this placement was made
    against (the first block of a letter set down near a block still in the start row)."""
    t_count = labels.num_frames
    moved_after = np.full(len(labels.objects), -1, dtype=np.int64)  # last Coupled-Motion frame per object
    for k in range(len(labels.hands)):
        frames = np.flatnonzero(labels.ho_relation[:, k] == COUPLED_MOTION)
        if len(frames):
            np.maximum.at(moved_after, labels.ho_object[frames, k].astype(np.int64), frames)
    for h in range(len(labels.hands)):
        rel, obj = labels.oo_relation[:, h], labels.oo_object[:, h]
        key = np.where(rel == E_OO, labels.ho_object[:, h].astype(np.int64) * 65536 + obj, -1)
        for s, e, k in runs_of(key):
            if k >= 0 and moved_after[k % 65536] >= e and e <= t_count:
                rel[s:e] = T_OO
