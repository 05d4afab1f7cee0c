"""`observation.state` and `action` of a human demonstration, in the robots' 14-D dual-arm layout.

Per hand `x y z roll pitch yaw gripper` (world frame, metres, radians 'xyz'), left first (`DUAL_ARM_NAMES`),
so demo datasets load and train like robot data:

- the left slot is the hand entity named `left_hand` (else the first hand whose name contains "left"), the right
  slot likewise; a missing hand leaves its slot at zeros, flagged invalid on every frame;
- masked hand frames (not detected) hold the last valid pose; frames before the first detection take the first
  valid pose. LeRobot's statistics need finite values, so the state never holds NaN; which frames were really
  seen is kept in `hand_valid` (T, 2) (stored in `SourceEpisode.metadata["hand_valid"]`);
- gripper = the back-end's openness in [0, 1] (1 = open), held like the pose where unknown; a back-end that gives
  no openness at all (aruco, tracks without one) writes `UNKNOWN_GRIPPER` = 0.5, "neither open nor closed";
- `action[t] = state[t + 1]` (the pose the hand goes to next, as a robot's commanded target is), the last frame
  repeats its own state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_data.tracks import Tracks

UNKNOWN_GRIPPER = 0.5


@dataclass
class HandState:
    state: np.ndarray  # (T, 14) float32
    action: np.ndarray  # (T, 14) float32
    hand_valid: np.ndarray  # (T, 2) bool, left/right pose observed on that frame
    hand_entities: tuple[str | None, str | None]


def hand_slot(tracks: Tracks, side: str) -> int | None:
    names = tracks.names
    hands = tracks.hands
    if f"{side}_hand" in names and f"{side}_hand" in [names[j] for j in hands]:
        return names.index(f"{side}_hand")
    for j in hands:
        if side in names[j].lower():
            return j
    return None


def hold_last(values: np.ndarray, valid: np.ndarray, default: np.ndarray | float) -> np.ndarray:
    """Fill invalid rows with the last valid row (first valid row before any); `default` if none is valid."""
    out = np.empty_like(values, dtype=np.float64)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        out[:] = default
        return out
    last = np.maximum.accumulate(np.where(valid, np.arange(len(valid)), -1))
    last[last < 0] = idx[0]
    return values[last].astype(np.float64)


def demo_hand_state(
    tracks: Tracks, openness: dict[str, np.ndarray] | None = None, unknown_gripper: float = UNKNOWN_GRIPPER
) -> HandState:
    openness = openness or {}
    t = tracks.num_frames
    state = np.zeros((t, 14), dtype=np.float64)
    hand_valid = np.zeros((t, 2), dtype=bool)
    names: list[str | None] = []
    for k, side in enumerate(("left", "right")):
        j = hand_slot(tracks, side)
        names.append(tracks.names[j] if j is not None else None)
        if j is None:
            continue
        ok = tracks.valid[:, j]
        hand_valid[:, k] = ok
        pose = np.concatenate([tracks.position[:, j], tracks.orientation[:, j]], axis=1)
        state[:, 7 * k : 7 * k + 6] = hold_last(pose, ok, 0.0)
        g = openness.get(tracks.names[j])
        if g is None:
            state[:, 7 * k + 6] = unknown_gripper
        else:
            g = np.asarray(g, dtype=np.float64)
            g_ok = ok & np.isfinite(g)
            state[:, 7 * k + 6] = np.clip(hold_last(g, g_ok, unknown_gripper), 0.0, 1.0)
    action = np.concatenate([state[1:], state[-1:]], axis=0)
    return HandState(state.astype(np.float32), action.astype(np.float32), hand_valid, (names[0], names[1]))
