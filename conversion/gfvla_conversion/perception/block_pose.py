"""One object's pose in the table frame from the 3D points of its visible surface and its known size.

The footprint (the points dropped onto the table plane) gives a minimum-area rectangle; where that does not fit the
object (longer than it, or no side seen whole) the rectangle whose sides the points lie along is tried: a block
whose top is hidden (a hand over it) shows only its side faces, an L of two edges, whose minimum-area rectangle lies
across the L's diagonal. The rectangle's sides are matched to the object's x and y extents (the longer side is x; a
prism's square footprint takes x from its ridge, the line of its highest points). An extent seen whole (within
`tolerance_m`) fixes the centre along that axis. An extent seen short is completed from the known size only where
the camera cannot see the far part: the missing part lies away from the camera (the block's own far side, e.g. only
its front face is seen while a hand covers its top); the centre moves by half the missing length away from the
camera. Everything else is masked (`None`): no extent seen whole, an extent longer than the object (two things
merged), a shortfall along an axis the camera looks across (an occluder, not the object's own far side). The
centre's height is the top of the visible surface less half the object's height, so a block held in the air is
placed where it is. Roll and pitch are not observed: the object is taken to stand upright on the table or in the
hand. The yaw is folded by the object's symmetry onto [-pi/n, pi/n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_conversion.perception.objects import ObjectSpec

# A side counts as seen across the camera's line of sight when the horizontal viewing direction makes at most
# this angle's cosine with it; completion needs the far part hidden behind the visible one.
COMPLETION_MIN_COS = 0.35
# A camera looking down more steeply than this sees the whole footprint of an upright block: nothing of it is
# hidden behind itself, so a short side there is an occluder and is never completed.
COMPLETION_MAX_ELEVATION = np.radians(60.0)


@dataclass(frozen=True)
class BlockEstimate:
    centre: np.ndarray  # (3,) table frame, metres
    yaw: float  # rad about the table normal, folded by the symmetry
    completed: bool  # some extent came from the known size rather than the points
    confidence: float  # in [0, 1]: share of the known footprint seen


def fold_yaw(yaw: float | np.ndarray, symmetry: int):
    period = 2 * np.pi / max(1, symmetry)
    return (np.asarray(yaw) + period / 2) % period - period / 2


def _rect(points2d: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Minimum-area rectangle: centre (2,), extents (2,) along (angle, angle + 90 deg), angle (rad)."""
    import cv2

    (cx, cy), (w, h), deg = cv2.minAreaRect(points2d.astype(np.float32))
    return np.array([cx, cy]), np.array([w, h]), float(np.radians(deg))


def _edge_rect(points2d: np.ndarray, coarse_deg: float = 2.0, fine_deg: float = 0.1, cap_m: float = 0.01):
    """The rectangle whose sides the points lie along: over orientations in [0, 90) degrees, the bounding box
    minimizing the mean distance of the points to its nearest side (each capped at `cap_m`, so points inside a
    seen face weigh alike at every orientation); a coarse search, then a fine one around its best. Same return
    as `_rect`."""
    p = points2d - points2d.mean(axis=0)

    def best(angles: np.ndarray) -> float:
        c, s = np.cos(angles), np.sin(angles)
        u = p[:, :1] * c + p[:, 1:] * s  # (N, A)
        v = -p[:, :1] * s + p[:, 1:] * c
        du = np.minimum(u - u.min(axis=0), u.max(axis=0) - u)
        dv = np.minimum(v - v.min(axis=0), v.max(axis=0) - v)
        score = np.minimum(np.minimum(du, dv), cap_m).mean(axis=0)
        return float(angles[int(np.argmin(score))])

    a = best(np.radians(np.arange(0.0, 90.0, coarse_deg)))
    a = best(a + np.radians(np.arange(-coarse_deg, coarse_deg + fine_deg / 2, fine_deg)))
    axes = np.stack([_axis(a), _axis(a + np.pi / 2)])
    q = points2d @ axes.T
    lo, hi = q.min(axis=0), q.max(axis=0)
    return ((lo + hi) / 2) @ axes, hi - lo, a


def _fits(ext: np.ndarray, known: np.ndarray, tolerance_m: float) -> bool:
    """Some pairing of the rectangle's sides with the object's extents has nothing longer than the object and a
    side seen whole."""
    return any(
        not np.any(e > known + tolerance_m) and np.any(e >= known - tolerance_m) for e in (ext, ext[::-1])
    )


def _axis(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


def block_pose(
    points: np.ndarray,
    spec: ObjectSpec,
    camera: np.ndarray,
    tolerance_m: float = 0.012,
) -> BlockEstimate | None:
    """`points` (N, 3): the object's visible surface in the table frame; `camera` (3,): the camera's position
    in the same frame."""
    if len(points) < 8:
        return None
    known_x, known_y, height = spec.size_m
    known = np.array([known_x, known_y])
    centre, ext, angle = _rect(points[:, :2])
    if not _fits(ext, known, tolerance_m):
        centre, ext, angle = _edge_rect(points[:, :2])
    if spec.shape == "prism" or abs(known_x - known_y) < tolerance_m:
        # Sides alike: x is the ridge (a prism), else the longer side seen.
        ridge = _ridge_angle(points, height) if spec.shape == "prism" else None
        if ridge is not None:
            x_first = abs(np.cos(ridge - angle)) >= abs(np.sin(ridge - angle))
        else:
            x_first = ext[0] >= ext[1]
    else:
        # Which rectangle side is the object's x: a pairing that fits (nothing longer than the object) with the
        # most sides seen whole, then the closer fit.
        def rank(e: np.ndarray) -> tuple[bool, int, float]:
            fits = not np.any(e > known + tolerance_m)
            return fits, int(np.count_nonzero(e >= known - tolerance_m)), -float(np.abs(e - known).sum())

        x_first = rank(ext) >= rank(ext[::-1])
    if not x_first:
        angle += np.pi / 2
        ext = ext[::-1]
    axes = np.stack([_axis(angle), _axis(angle + np.pi / 2)])  # rows: object x, object y in the table plane
    if np.any(ext > known + tolerance_m):
        return None  # larger than the object: merged with something of its colour
    whole = ext >= known - tolerance_m
    if not whole.any():
        return None  # no side seen whole: too little of it is visible to place it
    top = surface_top(points[:, 2])
    camera = np.asarray(camera, dtype=np.float64)
    away = centre - camera[:2]
    distance = max(float(np.linalg.norm(away)), 1e-9)
    away = away / distance
    steep = np.arctan2(camera[2] - top, distance) > COMPLETION_MAX_ELEVATION
    centre2 = centre.copy()
    for k in np.flatnonzero(~whole):
        cos = float(axes[k] @ away)
        if steep or abs(cos) < COMPLETION_MIN_COS:
            return None  # short where the camera would see it whole: something else hides part of it
        centre2 += np.sign(cos) * (known[k] - ext[k]) / 2 * axes[k]
    confidence = float(np.clip(np.prod(np.minimum(ext, known) / known), 0.0, 1.0))
    return BlockEstimate(
        np.array([centre2[0], centre2[1], top - height / 2]),
        float(fold_yaw(angle, spec.symmetry)),
        bool((~whole).any()),
        confidence,
    )


def surface_top(heights: np.ndarray, band_m: float = 0.003, share: float = 0.05) -> float:
    """The top of a visible surface: the highest height with at least `share` of the points within `band_m`
    below it. A few stray points above (a hand's edge taking the block's colour in a compressed video) do not
    count; a face seen edge-on, its heights spread evenly, still gives its top edge."""
    hs = np.sort(np.asarray(heights, dtype=np.float64))
    count = np.arange(1, len(hs) + 1) - np.searchsorted(hs, hs - band_m, side="left")
    dense = np.flatnonzero(count >= max(3, share * len(hs)))
    return float(hs[dense[-1]]) if dense.size else float(hs[-1])


def _ridge_angle(points: np.ndarray, height: float) -> float | None:
    """Direction of a prism's ridge: the long side of the rectangle around its highest points; None when those
    points do not form a line (the ridge is hidden)."""
    top = np.quantile(points[:, 2], 0.98)
    high = points[points[:, 2] > top - 0.3 * height]
    if len(high) < 6:
        return None
    _, ext, angle = _rect(high[:, :2])
    if max(ext) < 1.8 * max(min(ext), 1e-4):
        return None
    return angle if ext[0] >= ext[1] else angle + np.pi / 2
