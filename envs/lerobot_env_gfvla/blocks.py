"""The blocks: the paper's three shapes as data (collision geometry, grasp axis, symmetry, marker faces)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.12, 0.1),
    "blue": (0.12, 0.3, 0.85),
    "green": (0.1, 0.65, 0.2),
    "yellow": (0.95, 0.8, 0.1),
    "orange": (0.95, 0.5, 0.1),
    "purple": (0.55, 0.2, 0.7),
    "cyan": (0.1, 0.75, 0.8),
    "pink": (0.95, 0.45, 0.65),
    "brown": (0.5, 0.3, 0.15),
}


@dataclass(frozen=True)
class MarkerFace:
    """A marker plate on a face: centre, outward normal and the in-plane direction of the marker's +y (image up)."""

    center: tuple[float, float, float]
    normal: tuple[float, float, float]
    up: tuple[float, float, float]
    plate_m: float  # white plate side; the black marker is 6/8 of it (DICT_4X4 has 6 cells incl. border, +1 margin)


@dataclass(frozen=True)
class Shape:
    name: str
    half: tuple[float, float, float]  # bounding half-extents in the block frame (x along the long side)
    mesh: tuple[tuple[float, float, float], ...] | None  # convex hull vertices; None = box
    grasp_axis: (
        str  # block axis the fingers close along ("y" across a cuboid, "x" across a prism's end faces)
    )
    symmetry: int  # yaw symmetry order about z
    faces: tuple[MarkerFace, ...]
    mass: float

    @property
    def height(self) -> float:
        return 2 * self.half[2]

    def grasp_width(self) -> float:
        return 2 * self.half[{"x": 0, "y": 1}[self.grasp_axis]]


def _box_faces(hx, hy, hz, plate):
    c = 0.0003  # plates float 0.3 mm above the face so they never z-fight
    return (
        MarkerFace((0, 0, hz + c), (0, 0, 1), (0, 1, 0), plate),
        MarkerFace((hx + c, 0, 0), (1, 0, 0), (0, 0, 1), plate),
        MarkerFace((-hx - c, 0, 0), (-1, 0, 0), (0, 0, 1), plate),
        MarkerFace((0, hy + c, 0), (0, 1, 0), (0, 0, 1), plate),
        MarkerFace((0, -hy - c, 0), (0, -1, 0), (0, 0, 1), plate),
    )


def _prism():
    hx, hy, hz = 0.03, 0.03, 0.02  # 6 cm long, 6 cm wide base, 4 cm tall ridge along x
    verts = tuple((sx * hx, sy * hy, -hz) for sx in (-1, 1) for sy in (-1, 1)) + tuple(
        (sx * hx, 0.0, hz) for sx in (-1, 1)
    )
    n = np.array([0.0, 2 * hz, 2 * hy * 0.5])  # outward normal of the +y sloped face (rise 2hz over run hy)
    n = n / np.linalg.norm(n)
    up = np.cross(n, (1, 0, 0))  # in-plane, pointing up the slope
    up = up / np.linalg.norm(up) * np.sign(up[2])
    c = 0.0003
    mid = np.array([0.0, hy / 2, 0.0]) + c * n
    faces = (
        MarkerFace(tuple(mid), tuple(n), tuple(up), 0.04),
        MarkerFace((mid[0], -mid[1], mid[2]), (n[0], -n[1], n[2]), (up[0], -up[1], up[2]), 0.04),
    )
    return Shape("prism", (hx, hy, hz), verts, "x", 2, faces, 0.05)


SHAPES: dict[str, Shape] = {
    "cube": Shape("cube", (0.025, 0.025, 0.025), None, "y", 4, _box_faces(0.025, 0.025, 0.025, 0.042), 0.06),
    "cuboid": Shape("cuboid", (0.05, 0.025, 0.025), None, "y", 2, _box_faces(0.05, 0.025, 0.025, 0.042), 0.1),
    "prism": _prism(),
}
# Words an instruction uses for each shape (the paper's "long block", "square block", "triangle block").
SHAPE_WORDS = {"cube": "square block", "cuboid": "long block", "prism": "triangle block"}


@dataclass(frozen=True)
class BlockSpec:
    color: str
    shape: str

    @property
    def id(self) -> str:
        return f"{self.color}_{self.shape}"

    @property
    def geometry(self) -> Shape:
        return SHAPES[self.shape]


def marker_pose_in_entity(face: MarkerFace) -> np.ndarray:
    """T_entity_marker (4x4): OpenCV ArUco marker frame (x right, y up in the marker image, z out of the face)."""
    z = np.asarray(face.normal, float)
    y = np.asarray(face.up, float)
    x = np.cross(y, z)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, face.center
    return t
