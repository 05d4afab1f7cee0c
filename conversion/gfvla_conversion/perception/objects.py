"""The object list (`objects.yaml`): which coloured objects a marker-free demo shows, how big, how symmetric.

    objects:
      - {entity: red_cube, label: cube, color: [217, 31, 26], size_m: [0.05, 0.05, 0.05], symmetry: 4}
      - {entity: green_prism, label: prism, color: "#1aa633", size_m: [0.06, 0.06, 0.04], symmetry: 2,
         shape: prism}

`color` is the object's colour as the camera sees it, RGB 0-255 (three numbers or "#rrggbb"); only its
chromaticity (r, g, b divided by their sum) is compared, so shading changes brightness without changing the
match. `size_m` is the full extent along the object's own x (its long side), y and z. `symmetry` is the order
of the yaw symmetry about the vertical (4: a cube, 2: a cuboid or a prism, 1: none); yaws are reported folded
onto the first of the equivalent ones. `shape` is `box` (default) or `prism` (a triangular prism whose ridge
runs along x: its footprint is square, its yaw comes from the ridge).

Two objects whose chromaticities lie closer than `min_separation` cannot be told apart by colour: reading the
list fails with one line naming both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_data.fileio import read_document

OBJECTS_FILE = "objects.yaml"
SHAPES = ("box", "prism")
MIN_SEPARATION = 0.05  # chromaticity distance below which two listed colours count as one colour


@dataclass(frozen=True)
class ObjectSpec:
    entity: str
    label: str
    rgb: tuple[int, int, int]
    size_m: tuple[float, float, float]  # extent along the object's x (long side), y, z
    symmetry: int  # yaw symmetry order about the vertical
    shape: str  # box | prism

    @property
    def chroma(self) -> np.ndarray:
        return chromaticity(np.asarray(self.rgb, dtype=np.float64))

    @property
    def hex(self) -> str:
        return "#" + "".join(f"{c:02x}" for c in self.rgb)


@dataclass(frozen=True)
class ObjectList:
    objects: tuple[ObjectSpec, ...]
    source: str = "<memory>"

    def entities(self) -> list[tuple[str, str, str]]:
        """(name, kind, label) of every object, in list order."""
        return [(o.entity, "object", o.label) for o in self.objects]


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(r, g, b) / (r + g + b) over the last axis; (1/3, 1/3, 1/3) for black."""
    rgb = np.asarray(rgb, dtype=np.float32 if np.asarray(rgb).dtype == np.uint8 else np.float64)
    total = rgb.sum(axis=-1, keepdims=True)
    return np.where(total > 0, rgb / np.maximum(total, 1e-9), 1.0 / 3.0)


def _rgb(value, where: str) -> tuple[int, int, int]:
    if isinstance(value, str):
        text = value.strip().lstrip("#")
        if len(text) == 6:
            try:
                return tuple(int(text[i : i + 2], 16) for i in (0, 2, 4))  # type: ignore[return-value]
            except ValueError:
                pass
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        try:
            rgb = tuple(int(round(float(c))) for c in value)
        except (TypeError, ValueError):
            rgb = ()
        if len(rgb) == 3 and all(0 <= c <= 255 for c in rgb):
            return rgb  # type: ignore[return-value]
    raise GfvlaError(f"{where}: color {value!r}; give RGB 0-255 as three numbers or '#rrggbb'")


def read_objects(path: str | Path, min_separation: float = MIN_SEPARATION) -> ObjectList:
    path = Path(path)
    if not path.exists():
        raise GfvlaError(
            f"{path}: no object list; the rgbd_blocks back-end needs {OBJECTS_FILE} with each object's "
            "entity, color and size_m (see docs/perception.md)"
        )
    doc = read_document(path, "yaml")
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), list) or not doc["objects"]:
        raise GfvlaError(f"{path}: needs a non-empty 'objects' list of {{entity, color, size_m}}")
    objects: list[ObjectSpec] = []
    for k, o in enumerate(doc["objects"]):
        where = f"{path}: object #{k}"
        if not isinstance(o, dict):
            raise GfvlaError(f"{where}: is not a mapping; write {{entity: ..., color: ..., size_m: ...}}")
        missing = [key for key in ("entity", "color", "size_m") if key not in o]
        if missing:
            raise GfvlaError(f"{where}: missing key {missing[0]!r}; each object needs entity, color, size_m")
        try:
            size = tuple(float(s) for s in o["size_m"])
            symmetry = int(o.get("symmetry", 1))
        except (TypeError, ValueError):
            raise GfvlaError(
                f"{where}: size_m must be three numbers (metres) and symmetry an integer"
            ) from None
        if len(size) != 3 or not all(s > 0 for s in size):
            raise GfvlaError(
                f"{where}: size_m {o['size_m']!r}; give three positive extents x, y, z in metres"
            )
        if symmetry not in (1, 2, 4):
            raise GfvlaError(f"{where}: symmetry {symmetry}; use 1 (none), 2 (half turn) or 4 (quarter turn)")
        shape = str(o.get("shape", "box"))
        if shape not in SHAPES:
            raise GfvlaError(f"{where}: shape {shape!r}; use one of {list(SHAPES)}")
        entity = str(o["entity"])
        if entity in {s.entity for s in objects}:
            raise GfvlaError(f"{where}: entity {entity!r} appears twice; list each object once")
        objects.append(
            ObjectSpec(entity, str(o.get("label", entity)), _rgb(o["color"], where), size, symmetry, shape)  # type: ignore[arg-type]
        )
    for i, a in enumerate(objects):
        for b in objects[i + 1 :]:
            if np.linalg.norm(a.chroma - b.chroma) < min_separation:
                raise GfvlaError(
                    f"{path}: {a.entity} ({a.hex}) and {b.entity} ({b.hex}) have one colour; the rgbd_blocks "
                    "back-end tells objects apart by colour: give each object its own colour (or use markers)"
                )
    return ObjectList(tuple(objects), str(path))
