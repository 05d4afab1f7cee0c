"""The object list (`objects.yaml`): which coloured objects a marker-free demo shows, how big, how symmetric.

    objects:
      - {entity: red_cube, label: cube, color: [217, 31, 26], size_m: [0.05, 0.05, 0.05], symmetry: 4}
      - {entity: green_prism, label: prism, color: "#1aa633", size_m: [0.06, 0.06, 0.04], symmetry: 2,
         shape: prism}

`color` is the object's colour as the camera sees it, RGB 0-255 (three numbers or "#rrggbb"). Colours are
compared by hue and saturation (`colour_features`): the grey part of a colour (its smallest channel, which a
specular highlight raises on every channel alike) is removed before the rest is normalised, so shading and
highlights change brightness and saturation, not the hue. `size_m` is the full extent along the object's own x
(its long side), y and z. `symmetry` is the order of the yaw symmetry about the vertical (4: a cube, 2: a
cuboid or a prism, 1: none); yaws are known only modulo it. `shape` is `box` (default) or `prism` (a
triangular prism whose ridge runs along x: its footprint is square, its yaw comes from the ridge).

Two objects whose hues lie closer than `min_separation` with saturations closer than `SATURATION_TOLERANCE`
cannot be told apart by colour: reading the list fails with one line naming both; so does a grey, white or
black object (no hue to match).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_data.fileio import read_document

OBJECTS_FILE = "objects.yaml"
SHAPES = ("box", "prism")
MIN_SEPARATION = 0.12  # hue distance below which two listed colours of like saturation count as one colour
MIN_SATURATION = 0.25  # greyer pixels (table, skin in shade, white) have no hue worth matching
SATURATION_TOLERANCE = 0.3  # saturations further apart than this tell two colours of one hue apart


@dataclass(frozen=True)
class ObjectSpec:
    entity: str
    label: str
    rgb: tuple[int, int, int]
    size_m: tuple[float, float, float]  # extent along the object's x (long side), y, z
    symmetry: int  # yaw symmetry order about the vertical
    shape: str  # box | prism

    @property
    def hue(self) -> np.ndarray:
        return colour_features(np.asarray(self.rgb, dtype=np.float64))[0]

    @property
    def saturation(self) -> float:
        return float(colour_features(np.asarray(self.rgb, dtype=np.float64))[1])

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


def channel_range(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and largest channel of RGB colours (last axis), in their own dtype. Channel by channel: NumPy's
    reductions over a last axis of length 3 cost several times more."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return np.minimum(np.minimum(r, g), b), np.maximum(np.maximum(r, g), b)


def colour_features(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue vector and saturation of RGB colours (last axis): hue = (rgb - min) / sum(rgb - min), one of its
    channels 0 (zeros for a grey); saturation = (max - min) / max (0 for black)."""
    rgb = np.asarray(rgb)
    rgb = rgb.astype(np.float32) if rgb.dtype == np.uint8 else rgb.astype(np.float64)
    low, high = channel_range(rgb)
    chroma = rgb - low[..., None]
    total = chroma[..., 0] + chroma[..., 1] + chroma[..., 2]  # channel by channel, as in channel_range
    hue = chroma / np.maximum(total, 1e-6)[..., None]
    return hue, (high - low) / np.maximum(high, 1e-6)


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


def same_colour(a: ObjectSpec, b: ObjectSpec, min_separation: float = MIN_SEPARATION) -> bool:
    return bool(
        np.linalg.norm(a.hue - b.hue) < min_separation
        and abs(a.saturation - b.saturation) < SATURATION_TOLERANCE
    )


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
        spec = ObjectSpec(entity, str(o.get("label", entity)), _rgb(o["color"], where), size, symmetry, shape)  # type: ignore[arg-type]
        if spec.saturation < MIN_SATURATION:
            raise GfvlaError(
                f"{where}: color {spec.hex} is grey (saturation {spec.saturation:.2f} < {MIN_SATURATION}); the "
                "rgbd_blocks back-end matches hues: only coloured objects can be found"
            )
        objects.append(spec)
    for i, a in enumerate(objects):
        for b in objects[i + 1 :]:
            if same_colour(a, b, min_separation):
                raise GfvlaError(
                    f"{path}: {a.entity} ({a.hex}) and {b.entity} ({b.hex}) have one colour; the rgbd_blocks "
                    "back-end tells objects apart by colour: give each object its own colour (or use markers)"
                )
    return ObjectList(tuple(objects), str(path))
