"""The online engine's per-frame rules: one compiled step that decides a frame's relations from the past.

The windowed measures (1 s of samples) say reliably *that* a hand moves a block, but a trailing window says it
about half a window late. These rules decide *when* from the instantaneous signals, one frame at a time, with a
constant amount of state per entity (`OnlineState`); the same step runs in the batch labeller
(`gfvla_data.online.label_online`) and in the stream (`gfvla_data.online.OnlineEngine`). Numba caches the stream's
compiled `online._push`, which inlines `online_step`, under online.py's own file stamp: after editing only this
file, delete `gfvla_data/__pycache__/online.*.nb?` (or touch online.py), else the stream keeps the old rules.

Per object (smoothed positions, the trailing average of `smoothing_samples`):
  * **onset**: an object at rest starts moving when it is more than `ONSET_QUANTA` quanta from its rest
    position (the mean of its samples since it stopped), or when the mean of its displacement and that of a
    settled hand within reach (from the hand's own rest position) is more than `JOINT_SCALE` times that, its
    own displacement along the hand's more than `ALONG_SCALE` times that and half the hand's (of several such
    blocks, the one that follows the hand furthest): a carry starts both together, and the mean of two has
    1/sqrt(2) of the noise; a smooth start from rest grows as (t - t0)^3, so the onset is dated `CUBIC_BACK`
    times the frames since the statistic passed a third of its threshold before, plus the smoothing's lag;
  * **stop**: a moving object stops when its last `STOP_SAMPLES` positions all lie within `STOP_QUANTA` quanta
    of their mean (with the hand carrying it and their offset within `RIGID_QUANTA`, the mean of the two
    positions: less noise, the same threshold);
    the stop is dated at the middle one.
Per hand (instantaneous, unsmoothed distances: a hand leaving crosses `ho_distance_m` in one or two frames):
  * **Coupled-Motion** with a moving object within `ho_distance_m` whose displacement over the last
    `RIGID_SAMPLES` frames the hand shares (the paper's X = R Y + T: the hand-object offset changes by at most
    `RIGID_QUANTA` quanta plus half the object's displacement); of two hands, the one that shares it best;
  * **Docked** after Coupled-Motion with the object once it stops, while the hand stays within reach; a hand's
    HO relation ends when it leaves reach, or when another hand moves the block (a handover: dated where the
    other hand's carry is);
  * OO only with an HO relation, between the manipulated object and the others within `oo_distance_m`: the
    E-OO partner is the block a hand let go of most recently in range, else the nearest; **E-OO** with it when
    the hand is Docked or while the blocks approach (the distance fell by `APPROACH_QUANTA` quanta over the last
    `APPROACH_SAMPLES` frames), and it stays E-OO until they separate or move apart again; otherwise
    **T-OO** with the nearest.
With `lookahead_frames` L, a change found at frame s whose onset or stop is dated k frames back relabels the
last min(k, L) frames (not yet final).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, NONE, T_OO

ONSET_QUANTA = 0.45  # 4.5 mm at the 1 cm quantum: 5 times the smoothed noise of a 2 mm tracker
STOP_QUANTA = 0.15
STOP_SAMPLES = 5
RIGID_SAMPLES = 6
RIGID_QUANTA = 0.4
APPROACH_SAMPLES = 5
APPROACH_QUANTA = 0.2
RECEDE_QUANTA = 0.5
NOISE_SAMPLES = 15  # rest samples before an object's noise level replaces the default thresholds
ONSET_SIGMAS, ONSET_MIN = 3.0, 0.0005
STOP_SIGMAS, STOP_MIN = 1.0, 0.0003
JOINT_SCALE = 1.0 / np.sqrt(2.0)  # the mean of two independent displacements: 1/sqrt(2) of the noise
ALONG_SCALE = 1.0 / np.sqrt(3.0)  # of the (3D) onset threshold: ONSET_SIGMAS times the noise on one axis
CUBIC_BACK = 1.0 / (1.0 - 3.0 ** (-1.0 / 3.0))  # 3.26
RING = 16  # smoothed positions kept per entity: the longest look back of any rule above

# fp: float parameters; ip: integer parameters (indices below).
FP_D_HO, FP_D_OO, FP_ONSET, FP_STOP, FP_RIGID, FP_APPROACH, FP_RECEDE = range(7)
IP_LOOKAHEAD, IP_LAG = range(2)


@dataclass
class OnlineState:
    """Everything the step keeps between frames: O(entities) arrays, independent of the episode's length."""

    last_raw: np.ndarray  # (E, A) last valid instantaneous position (NaN before any)
    ring: np.ndarray  # (RING, E, A) smoothed positions of the last RING frames (NaN = masked)
    anchor_sum: np.ndarray  # (O, A) sum of the rest samples of each object
    anchor_n: np.ndarray  # (O,) int64 their count
    noise: np.ndarray  # (O, 2): sum of squared deviations of the rest samples from their mean; the noise
    # level (3D rms of a smoothed rest sample) last measured over NOISE_SAMPLES or more of them, -1 before
    moving: np.ndarray  # (O,) int64 1 while the object moves
    changed_at: np.ndarray  # (O,) int64 the frame its last onset / stop is dated at
    prev: np.ndarray  # (H, 4) int64 previous frame's ho_rel, ho_obj, oo_rel, oo_obj
    released: np.ndarray  # (O,) int64 the frame a hand last let go of each object (-1: never)
    oo_ref: np.ndarray  # (H,) smallest distance to the E-OO partner during the current E-OO run
    hand_sum: np.ndarray  # (H, A) sum of each hand's smoothed samples since it last settled
    hand_n: np.ndarray  # (H,) int64 their count (0 while the hand moves)

    @classmethod
    def new(cls, e_count: int, a_count: int, h_count: int, o_count: int) -> OnlineState:
        prev = np.zeros((h_count, 4), dtype=np.int64)
        prev[:, 1] = prev[:, 3] = -1
        return cls(
            last_raw=np.full((e_count, a_count), np.nan),
            ring=np.full((RING, e_count, a_count), np.nan),
            anchor_sum=np.zeros((o_count, a_count)),
            anchor_n=np.zeros(o_count, dtype=np.int64),
            noise=np.tile(np.array([0.0, -1.0]), (o_count, 1)),
            moving=np.zeros(o_count, dtype=np.int64),
            changed_at=np.zeros(o_count, dtype=np.int64),
            prev=prev,
            released=np.full(o_count, -1, dtype=np.int64),
            oo_ref=np.full(h_count, np.inf),
            hand_sum=np.zeros((h_count, a_count)),
            hand_n=np.zeros(h_count, dtype=np.int64),
        )

    def arrays(self) -> tuple:
        return (
            self.last_raw,
            self.ring,
            self.anchor_sum,
            self.anchor_n,
            self.noise,
            self.moving,
            self.changed_at,
            self.prev,
            self.released,
            self.oo_ref,
            self.hand_sum,
            self.hand_n,
        )


def parameters(config, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The step's parameter arrays from an `EngineConfig` (thresholds in metres, lags in frames)."""
    q = config.quantum_m
    fp = np.array(
        [
            config.ho_distance_m,
            config.oo_distance_m,
            ONSET_QUANTA * q,
            STOP_QUANTA * q,
            RIGID_QUANTA * q,
            APPROACH_QUANTA * q,
            RECEDE_QUANTA * q,
        ]
    )
    lag = (config.smoothing_samples - 1) // 2  # a trailing average of n samples lags by (n - 1) / 2 frames
    ip = np.array([config.lookahead_frames, lag], dtype=np.int64)
    return fp, ip


@njit(cache=True, inline="always")
def _dist(a, b):
    s = 0.0
    for x in range(a.shape[0]):
        d = a[x] - b[x]
        s += d * d
    return np.sqrt(s)


@njit(cache=True, inline="always")
def _rest_dev(p, p_sum, p_n, q, q_sum, q_n):
    """Length of the mean of p's and q's displacements from their rest positions (sum / count); p = q: p's."""
    s = 0.0
    for x in range(p.shape[0]):
        d = 0.5 * ((p[x] - p_sum[x] / p_n) + (q[x] - q_sum[x] / q_n))
        s += d * d
    return np.sqrt(s)


@njit(cache=True, inline="always")
def _ring_mean(ring, s, e, mean):
    """mean = entity e's last STOP_SAMPLES smoothed positions averaged; False if one of them is masked."""
    for k in range(STOP_SAMPLES):
        q = ring[(s - k) % RING, e]
        if not np.isfinite(q[0]):
            return False
        for x in range(mean.shape[0]):
            mean[x] += q[x] / STOP_SAMPLES
    return True


@njit(cache=True, inline="always")
def _spread(ring, s, e, e_mean, f, f_mean):
    """Of the mean of e's and f's last STOP_SAMPLES deviations from their means (e = f: e's own): the largest
    length and the sum of squared lengths."""
    spread, m2 = 0.0, 0.0
    for k in range(STOP_SAMPLES):
        d2 = 0.0
        for x in range(e_mean.shape[0]):
            d = 0.5 * ((ring[(s - k) % RING, e, x] - e_mean[x]) + (ring[(s - k) % RING, f, x] - f_mean[x]))
            d2 += d * d
        spread, m2 = max(spread, np.sqrt(d2)), m2 + d2
    return spread, m2


@njit(cache=True, inline="always")
def _offset_change(ring, s, e, f):
    """How far the offset f - e moved between the oldest and the newest of the last STOP_SAMPLES samples."""
    old, new = (s - STOP_SAMPLES + 1) % RING, s % RING
    d2 = 0.0
    for x in range(ring.shape[2]):
        d = (ring[new, f, x] - ring[new, e, x]) - (ring[old, f, x] - ring[old, e, x])
        d2 += d * d
    return np.sqrt(d2)


@njit(cache=True, inline="always")
def _thresholds(noise, o, fp):
    """Onset and stop thresholds of object o: from its measured noise level, the defaults before it is known."""
    if noise[o, 1] >= 0.0:
        onset = min(max(ONSET_SIGMAS * noise[o, 1], ONSET_MIN), fp[FP_ONSET])
        return onset, min(max(STOP_SIGMAS * noise[o, 1], STOP_MIN), fp[FP_STOP])
    return fp[FP_ONSET], fp[FP_STOP]


@njit(cache=True)
def online_step(
    s,
    raw,
    sm,
    hands,
    objs,
    fp,
    ip,
    last_raw,
    ring,
    anchor_sum,
    anchor_n,
    noise,
    moving,
    changed_at,
    prev,
    released,
    oo_ref,
    hand_sum,
    hand_n,
    out,
):  # pragma: no cover - compiled
    """Decide frame s from raw (E, A) and smoothed (E, A) positions (NaN = masked). Writes out[h] = (ho_rel,
    ho_obj, oo_rel, oo_obj, back): back = how many frames before s the HO change is dated (0 = at s)."""
    e_count, a_count = raw.shape
    h_count, o_count = hands.shape[0], objs.shape[0]
    d_ho, d_oo = fp[FP_D_HO], fp[FP_D_OO]
    lag = ip[IP_LAG]
    for e in range(e_count):
        ok = True
        for x in range(a_count):
            if not np.isfinite(raw[e, x]):
                ok = False
        if ok:
            for x in range(a_count):
                last_raw[e, x] = raw[e, x]
    slot = s % RING
    for e in range(e_count):
        for x in range(a_count):
            ring[slot, e, x] = sm[e, x]
    filled = min(s + 1, RING)

    # A carry starts the block and the hand holding it together, and the mean of their two displacements from rest
    # has 1/sqrt(2) of the noise: a hand at rest beside a resting block that starts with it tells the onset at
    # JOINT_SCALE of the threshold. The block must follow the hand on its own: its displacement along the hand's
    # more than ONSET_SIGMAS times its noise on one axis, and more than half the hand's (nearer moving with the
    # hand than staying: a hand leaving a block, or starting another beside it, is not a carry of this one); a
    # hand starts one block, the one that follows it furthest.
    pick = np.full(h_count, -1, dtype=np.int64)
    for h in range(h_count):
        q = sm[hands[h]]
        if hand_n[h] < STOP_SAMPLES or not np.isfinite(q[0]):
            continue
        furthest = 0.0
        for o in range(o_count):
            p = sm[objs[o]]
            if moving[o] == 1 or anchor_n[o] == 0 or not np.isfinite(p[0]):
                continue
            if not _dist(last_raw[hands[h]], last_raw[objs[o]]) <= d_ho:
                continue
            onset = _thresholds(noise, o, fp)[0]
            joint = _rest_dev(p, anchor_sum[o], anchor_n[o], q, hand_sum[h], hand_n[h])
            along, mine = 0.0, 0.0
            for x in range(a_count):
                dh = q[x] - hand_sum[h, x] / hand_n[h]
                along += (p[x] - anchor_sum[o, x] / anchor_n[o]) * dh
                mine += dh * dh
            mine = np.sqrt(mine)
            along /= max(mine, 1e-12)
            if (
                joint > onset * JOINT_SCALE
                and along > max(onset * ALONG_SCALE, 0.5 * mine)
                and along > furthest
            ):
                pick[h], furthest = o, along

    # Objects: onset and stop.
    for o in range(o_count):
        p = sm[objs[o]]
        if not np.isfinite(p[0]):
            continue
        # Thresholds from the object's own measured noise (a tracker's jitter), the defaults before it is known.
        onset, stop = _thresholds(noise, o, fp)
        if moving[o] == 0:
            if anchor_n[o] == 0:
                for x in range(a_count):
                    anchor_sum[o, x] = p[x]
                anchor_n[o] = 1
                noise[o, 0] = 0.0
                continue
            dev = _rest_dev(p, anchor_sum[o], anchor_n[o], p, anchor_sum[o], anchor_n[o])
            with_hand = -1
            if not dev > onset:
                for h in range(h_count):
                    if pick[h] == o:
                        with_hand = h
            if dev > onset or with_hand >= 0:
                moving[o] = 1
                # A smooth start from rest grows as (t - t0)^3: from the frames since it passed a third of the
                # threshold, t0 lies CUBIC_BACK times as many frames back; less the smoothing's lag.
                he = objs[o] if with_hand < 0 else hands[with_hand]
                a_sum = anchor_sum[o] if with_hand < 0 else hand_sum[with_hand]
                a_n = anchor_n[o] if with_hand < 0 else hand_n[with_hand]
                third = (onset if with_hand < 0 else onset * JOINT_SCALE) / 3.0
                k = 1
                while k < filled:
                    q = ring[(s - k) % RING, objs[o]]
                    r = ring[(s - k) % RING, he]
                    if np.isfinite(q[0]) and np.isfinite(r[0]):
                        if _rest_dev(q, anchor_sum[o], anchor_n[o], r, a_sum, a_n) <= third:
                            break
                    k += 1
                changed_at[o] = s - int(round(CUBIC_BACK * (k - 0.5))) - lag
            else:
                n = anchor_n[o]
                for x in range(a_count):  # Welford: the squared deviations from the running mean
                    before = anchor_sum[o, x] / n
                    anchor_sum[o, x] += p[x]
                    noise[o, 0] += (p[x] - before) * (p[x] - anchor_sum[o, x] / (n + 1))
                anchor_n[o] = n + 1
                if n + 1 >= NOISE_SAMPLES:
                    noise[o, 1] = np.sqrt(noise[o, 0] / n)
        elif filled >= STOP_SAMPLES:
            mean = np.zeros(a_count)
            if _ring_mean(ring, s, objs[o], mean):
                spread, m2 = _spread(ring, s, objs[o], mean, objs[o], mean)
                # The hand carrying it stops with it: the mean of the two has half the noise variance, so noise
                # breaks a settled run of samples less often (the same threshold: a creeping carry moves both).
                # Only while the hand still holds it (their offset over those samples within the rigid
                # tolerance): a hand that opens and withdraws from a block at rest says nothing of the block.
                hand_mean = np.zeros(a_count)
                for h in range(h_count):
                    hand_mean[:] = 0.0
                    if (
                        prev[h, 0] == COUPLED_MOTION
                        and prev[h, 1] == o
                        and _ring_mean(ring, s, hands[h], hand_mean)
                        and _offset_change(ring, s, objs[o], hands[h]) <= fp[FP_RIGID]
                    ):
                        spread = _spread(ring, s, objs[o], mean, hands[h], hand_mean)[0]
                if spread <= stop:
                    moving[o] = 0
                    for x in range(a_count):
                        anchor_sum[o, x] = mean[x] * STOP_SAMPLES
                    anchor_n[o] = STOP_SAMPLES
                    noise[o, 0] = m2
                    changed_at[o] = s - (STOP_SAMPLES - 1) // 2  # the settled samples straddle the stop

    # Hands at rest: the mean of their smoothed samples since they settled (the joint onset above); a hand
    # settles as an object stops, and moves again once it is the default onset threshold from that mean.
    for h in range(h_count):
        p = sm[hands[h]]
        if not np.isfinite(p[0]):
            continue
        if hand_n[h] > 0 and _rest_dev(p, hand_sum[h], hand_n[h], p, hand_sum[h], hand_n[h]) > fp[FP_ONSET]:
            hand_n[h] = 0
        if hand_n[h] > 0:
            for x in range(a_count):
                hand_sum[h, x] += p[x]
            hand_n[h] += 1
        elif filled >= STOP_SAMPLES:
            mean = np.zeros(a_count)
            if (
                _ring_mean(ring, s, hands[h], mean)
                and _spread(ring, s, hands[h], mean, hands[h], mean)[0] <= fp[FP_STOP]
            ):
                for x in range(a_count):
                    hand_sum[h, x] = mean[x] * STOP_SAMPLES
                hand_n[h] = STOP_SAMPLES

    # Hands: which moving object in reach does each one move rigidly (the smallest mismatch wins).
    best = np.full(h_count, -1, dtype=np.int64)
    best_err = np.full(h_count, np.inf)
    back_slot = (s - RIGID_SAMPLES) % RING
    for h in range(h_count):
        he = hands[h]
        if s < RIGID_SAMPLES or not np.isfinite(sm[he, 0]) or not np.isfinite(ring[back_slot, he, 0]):
            continue
        for o in range(o_count):
            oe = objs[o]
            if moving[o] == 0 or not _dist(last_raw[he], last_raw[oe]) <= d_ho:
                continue
            if not (np.isfinite(sm[oe, 0]) and np.isfinite(ring[back_slot, oe, 0])):
                continue
            err = 0.0
            own = 0.0
            for x in range(a_count):
                dh = sm[he, x] - ring[back_slot, he, x]
                do = sm[oe, x] - ring[back_slot, oe, x]
                err += (dh - do) * (dh - do)
                own += do * do
            err, own, mine = np.sqrt(err), np.sqrt(own), _dist(sm[he], ring[back_slot, he])
            # A new coupling needs both to move (a resting hand next to a block whose track jumps is not one).
            kept = prev[h, 0] == COUPLED_MOTION and prev[h, 1] == o
            half = 0.5 * _thresholds(noise, o, fp)[0]
            moved = kept or (own >= half and mine >= half)
            if moved and err <= fp[FP_RIGID] + 0.5 * own and err < best_err[h]:
                best[h], best_err[h] = o, err
    for h in range(h_count):  # one mover per object: the hand that shares its motion best
        for g in range(h_count):
            if g != h and best[h] >= 0 and best[g] == best[h] and best_err[g] < best_err[h]:
                best[h] = -1
    for h in range(h_count):
        he = hands[h]
        p_rel, p_obj, p_oo, p_oo_obj = prev[h, 0], prev[h, 1], prev[h, 2], prev[h, 3]
        rel, obj, back = NONE, -1, 0
        if best[h] >= 0:
            rel, obj = COUPLED_MOTION, best[h]
            if not (p_rel == COUPLED_MOTION and p_obj == obj):
                back = s - changed_at[obj] if moving[obj] == 1 else 0
        elif p_rel != NONE and _dist(last_raw[he], last_raw[objs[p_obj]]) <= d_ho:
            taken = False
            for g in range(h_count):
                if g != h and best[g] == p_obj:
                    taken = True
                    if p_rel == DOCKED and moving[p_obj] == 1:
                        # The other hand's carry is dated from the block's onset: this hand's hold ends there.
                        back = s - changed_at[p_obj]
            if not taken:
                if moving[p_obj] == 0:
                    rel, obj = DOCKED, p_obj
                    if p_rel == COUPLED_MOTION:
                        back = s - changed_at[p_obj]
                else:
                    rel, obj = p_rel, p_obj  # moving, but this frame's match is noisy: keep the relation
        if p_rel != NONE and (rel == NONE or obj != p_obj):
            released[p_obj] = s
        # OO: the manipulated object against the others in range.
        r_oo, b_oo = NONE, -1
        if rel != NONE:
            m = objs[obj]
            near, near_d, last, when = -1, np.inf, -1, -1
            for j in range(o_count):
                if j == obj:
                    continue
                d = _dist(last_raw[m], last_raw[objs[j]])
                if d <= d_oo:
                    if d < near_d:
                        near, near_d = j, d
                    if released[j] > when:
                        last, when = j, released[j]
            if near >= 0:
                cand = last if last >= 0 else near
                ds_now = _dist(sm[m], sm[objs[cand]])
                a_slot = (s - APPROACH_SAMPLES) % RING
                ds_ago = _dist(ring[a_slot, m], ring[a_slot, objs[cand]]) if s >= APPROACH_SAMPLES else np.nan
                sticky = p_oo == E_OO and p_oo_obj == cand and p_obj == obj
                if sticky and not ds_now > oo_ref[h] + fp[FP_RECEDE]:
                    r_oo, b_oo = E_OO, cand
                elif rel == DOCKED or ds_now < ds_ago - fp[FP_APPROACH]:
                    r_oo, b_oo = E_OO, cand
                else:
                    r_oo, b_oo = T_OO, near
                if r_oo == E_OO:
                    if sticky and np.isfinite(ds_now):
                        oo_ref[h] = min(oo_ref[h], ds_now)
                    elif not sticky:
                        oo_ref[h] = ds_now if np.isfinite(ds_now) else np.inf
        out[h, 0], out[h, 1], out[h, 2], out[h, 3], out[h, 4] = (
            rel,
            obj,
            r_oo,
            b_oo,
            min(back, ip[IP_LOOKAHEAD]),
        )
        prev[h, 0], prev[h, 1], prev[h, 2], prev[h, 3] = rel, obj, r_oo, b_oo


@njit(cache=True)
def label_frames(
    raw_tea,
    sm_tea,
    hands,
    objs,
    fp,
    ip,
    last_raw,
    ring,
    anchor_sum,
    anchor_n,
    noise,
    moving,
    changed_at,
    prev,
    released,
    oo_ref,
    hand_sum,
    hand_n,
    ho_rel,
    ho_obj,
    oo_rel,
    oo_obj,
):  # pragma: no cover - compiled
    """The step over every frame of (T, E, A) raw and smoothed positions, into (T, H) label arrays; a change
    dated back relabels up to `lookahead_frames` frames before it."""
    t_count = raw_tea.shape[0]
    h_count = hands.shape[0]
    out = np.zeros((h_count, 5), dtype=np.int64)
    for s in range(t_count):
        online_step(
            s,
            raw_tea[s],
            sm_tea[s],
            hands,
            objs,
            fp,
            ip,
            last_raw,
            ring,
            anchor_sum,
            anchor_n,
            noise,
            moving,
            changed_at,
            prev,
            released,
            oo_ref,
            hand_sum,
            hand_n,
            out,
        )
        write_frame(s, out, ho_rel, ho_obj, oo_rel, oo_obj)


@njit(cache=True)
def write_frame(s, out, ho_rel, ho_obj, oo_rel, oo_obj):  # pragma: no cover - compiled
    """Row s of the label arrays from the step's output, and the rows its dated-back change relabels.
    `ho_rel` etc. may be a ring (the stream's pending frames): row s lives at s % len."""
    n = ho_rel.shape[0]
    for h in range(out.shape[0]):
        for k in range(out[h, 4] + 1):
            if s - k < 0:
                break
            r = (s - k) % n
            ho_rel[r, h], ho_obj[r, h], oo_rel[r, h], oo_obj[r, h] = (
                out[h, 0],
                out[h, 1],
                out[h, 2],
                out[h, 3],
            )
