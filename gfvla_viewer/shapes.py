"""Pure: what an object looks like in the 3D view, from its roster name and label.

The shape is the first shape word in the label or name (`cube`, `cuboid`, `prism` / `triangle`), with the
simulated block world's dimensions; the colour is `gfvla_data.palette.object_color`. An object with no shape
word is drawn as a 5 cm cube: the viewer has no other source for its geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_data.palette import UNKNOWN_OBJECT_COLOR, object_color, rgb

PRISM_HALF = (0.03, 0.03, 0.02)  # 6 cm long, 6 cm wide base, 4 cm tall ridge along x


def _prism_mesh() -> tuple[np.ndarray, np.ndarray]:
    hx, hy, hz = PRISM_HALF
    verts = np.array(
        [(sx * hx, sy * hy, -hz) for sx in (-1, 1) for sy in (-1, 1)]
        + [(sx * hx, 0.0, hz) for sx in (-1, 1)],
        dtype=np.float64,
    )
    # vertices: 0 (-,-) 1 (-,+) 2 (+,-) 3 (+,+) at the base; 4 (-x) 5 (+x) on the ridge
    tris = np.array(
        [(0, 2, 1), (1, 2, 3), (0, 4, 2), (2, 4, 5), (1, 3, 4), (3, 5, 4), (0, 1, 4), (2, 5, 3)],
        dtype=np.uint32,
    )
    return verts, tris


BOX_HALF = {"cube": (0.025, 0.025, 0.025), "cuboid": (0.05, 0.025, 0.025)}
SHAPE_WORDS = {
    "cube": "cube",
    "cuboid": "cuboid",
    "prism": "prism",
    "triangle": "prism",
    "triangular": "prism",
}


@dataclass(frozen=True)
class ObjectLook:
    shape: str  # "cube", "cuboid" or "prism"
    color: tuple[int, int, int]
    half_size: tuple[float, float, float]
    mesh: tuple[np.ndarray, np.ndarray] | None = (
        None  # (vertices in the object frame, triangles) for non-boxes
    )


def object_look(name: str, label: str = "") -> ObjectLook:
    shape = "cube"
    for word in f"{label}_{name}".lower().replace("-", "_").split("_"):
        if word in SHAPE_WORDS:
            shape = SHAPE_WORDS[word]
            break
    color = object_color(name)
    color = rgb(object_color(label) if color == UNKNOWN_OBJECT_COLOR else color)
    if shape == "prism":
        return ObjectLook(shape, color, PRISM_HALF, _prism_mesh())
    return ObjectLook(shape, color, BOX_HALF[shape])
