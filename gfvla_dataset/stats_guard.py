"""Normalization statistics a policy can trust: a floor on each input component's scale.

LeRobot normalizes an input with MEAN_STD as `(x - mean) / (std + 1e-8)` (MIN_MAX and the quantile modes likewise
divide by the range). A component that is constant up to sensor or simulator noise (the grippers' and a block's
roll and pitch, an arm that never moves in a one-handed task) has a std of about 1e-4, so a 5 mrad tilt is 40 σ
and a tipped block thousands of σ: the policy leaves its training distribution exactly when the scene changes.

The guard replaces each component's scale by `max(scale, floor)`; the centre (mean, or the middle of the range) is
kept. gfvla datasets are in SI units (positions in m, angles in rad, gripper openness in [0, 1]), whose physical
resolution is taken as `RESOLUTION` = 1e-3 (1 mm, 1 mrad, 0.1 % of the gripper's travel). The default floor,
`DEFAULT_FLOOR` = 1e-2 (1 cm, 10 mrad), is ten times that, so a change of one resolution step moves a normalized
input by at most 0.1, and a component with a real spread above the floor is left exactly as LeRobot computed it.
(The original ACT code clips std at 1e-2 for the same reason; LeRobot adds only 1e-8.)

Pure functions on LeRobot's statistics dicts (`{feature: {"mean": ..., "std": ..., "min": ..., ...}}`, numpy
arrays or tensors); nothing here reads or writes a file.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

RESOLUTION = 1e-3
DEFAULT_FLOOR = 1e-2
# Inputs a policy normalizes that hold physical quantities (images have their own statistics; the scene graph's
# encoding is never normalized by GF-VLA, and other policies do not read it).
GUARDED_INPUTS = ("observation.state", "observation.environment_state")
# (low, high) statistic pairs whose spread LeRobot divides by, beside mean/std.
RANGE_PAIRS = (("min", "max"), ("q01", "q99"), ("q10", "q90"))


@dataclass(frozen=True)
class GuardedComponent:
    """One input component whose scale was raised to the floor."""

    feature: str
    index: int
    name: str
    std: float  # the dataset's own std of this component
    floor: float

    def to_dict(self) -> dict:
        return asdict(self)


def component_names(feature: Mapping[str, Any] | None, width: int) -> list[str]:
    """The names of a feature's components from its info.json entry (a list, or {"axes"/"motors": list}), else
    `[0]`, `[1]`, ..."""
    names = (feature or {}).get("names")
    if isinstance(names, dict):
        names = next((v for v in names.values() if isinstance(v, list)), None)
    if isinstance(names, list) and len(names) == width and all(isinstance(n, str) for n in names):
        return list(names)
    return [f"[{i}]" for i in range(width)]


def _array(value) -> np.ndarray:
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float64)


def _like(original, values: np.ndarray):
    """`values` in the container type and dtype of `original` (numpy array, tensor or list)."""
    if hasattr(original, "detach"):
        import torch

        return torch.as_tensor(values, dtype=original.dtype, device=original.device)
    if isinstance(original, np.ndarray):
        return values.astype(original.dtype)
    return values.tolist()


def tiny_spread(
    stats: Mapping[str, Mapping[str, Any]],
    features: Mapping[str, Any] | None = None,
    keys: Iterable[str] = GUARDED_INPUTS,
    below: float = RESOLUTION,
) -> list[GuardedComponent]:
    """The input components whose std is below `below` (default: the physical resolution), named from
    `features` (info.json's) where it names them."""
    found = []
    for key in keys:
        if key not in stats or "std" not in stats[key]:
            continue
        std = _array(stats[key]["std"]).reshape(-1)
        names = component_names((features or {}).get(key), std.size)
        found += [
            GuardedComponent(key, i, names[i], float(std[i]), below) for i in np.flatnonzero(std < below)
        ]
    return found


def guard_stats(
    stats: Mapping[str, Mapping[str, Any]],
    floor: float = DEFAULT_FLOOR,
    keys: Iterable[str] = GUARDED_INPUTS,
    features: Mapping[str, Any] | None = None,
) -> tuple[dict[str, dict[str, Any]], list[GuardedComponent]]:
    """A copy of `stats` in which every component of `keys` has a scale of at least `floor`: std raised to the
    floor, and each (low, high) pair (min/max, q01/q99, q10/q90) widened around its middle to at least 2 x floor.
    Returns the new statistics (same containers and dtypes) and the components whose std was raised. Features not
    in `keys`, and every component already spread wider than the floor, are left exactly as they were."""
    if not floor > 0:
        raise ValueError(f"floor={floor}: must be positive")
    out = {k: dict(v) for k, v in stats.items()}
    raised: list[GuardedComponent] = []
    for key in keys:
        if key not in out:
            continue
        entry = out[key]
        if "std" in entry:
            std = _array(entry["std"])
            low = std < floor
            if low.any():
                names = component_names((features or {}).get(key), std.size)
                raised += [
                    GuardedComponent(key, int(i), names[int(i)], float(std.reshape(-1)[i]), floor)
                    for i in np.flatnonzero(low.reshape(-1))
                ]
                entry["std"] = _like(entry["std"], np.where(low, floor, std))
        for lo_name, hi_name in RANGE_PAIRS:
            if lo_name in entry and hi_name in entry:
                lo, hi = _array(entry[lo_name]), _array(entry[hi_name])
                narrow = (hi - lo) < 2 * floor
                if narrow.any():
                    mid = (lo + hi) / 2
                    entry[lo_name] = _like(entry[lo_name], np.where(narrow, mid - floor, lo))
                    entry[hi_name] = _like(entry[hi_name], np.where(narrow, mid + floor, hi))
    return out, raised
