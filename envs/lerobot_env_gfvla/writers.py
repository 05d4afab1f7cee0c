"""Small file writers shared by the recorders: 16-bit depth PNG, JSON/YAML, atomic output dirs (H.264 video:
`gfvla_dataset.video_writer`)."""

from __future__ import annotations

import json
import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import yaml

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.blocks import COLORS, SHAPES, BlockSpec
from lerobot_env_gfvla.scene import ARUCO_DICT_NAME, CameraSpec, Marker


def write_depth_png(path: Path, depth_m: np.ndarray, max_m: float = 10.0) -> None:
    mm = np.where((depth_m > 0) & (depth_m < max_m), np.round(depth_m * 1000.0), 0).astype(np.uint16)
    cv2.imwrite(str(path), mm, [cv2.IMWRITE_PNG_COMPRESSION, 1])  # level 1: fast, still lossless


def calibration(cam: CameraSpec, width: int, height: int) -> dict:
    k = cam.intrinsics(width, height)
    return {
        **k,
        "T_world_camera": cam.T_world_camera().round(6).tolist(),
        "depth_scale_m": 0.001,
        "model": "pinhole",
        "frame_id": f"camera_{cam.name}",
    }


def write_json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=1) + "\n")


def write_markers_yaml(path: Path, markers: list[Marker]) -> None:
    doc = {
        "dictionary": ARUCO_DICT_NAME,
        "markers": [
            {
                "id": m.id,
                "entity": m.entity,
                "kind": m.kind,
                "label": m.label,
                "size_m": round(m.size_m, 6),
                "T_entity_marker": np.round(m.T_entity_marker, 6).tolist(),
            }
            for m in markers
        ],
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def write_objects_yaml(path: Path, blocks: list[BlockSpec]) -> None:
    """The object list of a marker-free perception back-end: each block's colour (its material's RGB), size and
    yaw symmetry (docs/perception.md)."""
    doc = {
        "objects": [
            {
                "entity": b.id,
                "label": b.shape,
                "color": [int(round(255 * c)) for c in COLORS[b.color]],
                "size_m": [round(2 * h, 6) for h in SHAPES[b.shape].half],
                "symmetry": SHAPES[b.shape].symmetry,
                "shape": "prism" if b.shape == "prism" else "box",
            }
            for b in blocks
        ]
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


@contextmanager
def atomic_dir(out: Path):
    """Yield a temporary sibling directory that becomes `out` only if the block finishes."""
    out = Path(out)
    if out.exists():
        raise GfvlaError(f"--out {out}: already exists; pass a new directory (nothing is overwritten)")
    if not out.parent.exists():
        raise GfvlaError(f"--out {out}: parent directory {out.parent} does not exist; create it first")
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    tmp.rename(out)
