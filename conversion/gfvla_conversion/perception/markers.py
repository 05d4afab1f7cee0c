"""The marker map (`markers.yaml`): which ArUco id is on which hand or object, how big, and where on it.

    dictionary: DICT_4X4_50
    markers:
      - {id: 0, entity: left_hand, kind: hand, label: hand, size_m: 0.04,
         T_entity_marker: [[1,0,0,0],[0,1,0,0],[0,0,1,0.02],[0,0,0,1]]}   # marker pose in the entity frame

The marker frame is OpenCV's ArUco convention: origin at the marker centre, x to the right of the printed image,
y up, z out of the printed face; corners top-left, top-right, bottom-right, bottom-left at (+-s/2, +-s/2, 0).
`T_entity_marker` may be given as 4 rows of 4 or as 16 numbers, row-major.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_data.fileio import read_document


@dataclass(frozen=True)
class MarkerSpec:
    id: int
    entity: str
    kind: str  # hand | object
    label: str
    size_m: float
    T_entity_marker: np.ndarray  # 4x4


@dataclass
class MarkerMap:
    dictionary: str
    markers: dict[int, MarkerSpec]
    source: str = "<memory>"

    def entities(self) -> list[tuple[str, str, str]]:
        """(name, kind, label) of every entity, hands first, in first-seen order."""
        seen: dict[str, tuple[str, str, str]] = {}
        for m in self.markers.values():
            seen.setdefault(m.entity, (m.entity, m.kind, m.label))
        return sorted(seen.values(), key=lambda e: e[1] != "hand")


def read_markers(path: str | Path) -> MarkerMap:
    import cv2

    path = Path(path)
    if not path.exists():
        raise GfvlaError(
            f"{path}: no marker map; the aruco back-end needs markers.yaml (see docs/perception.md)"
        )
    doc = read_document(path, "yaml")
    if not isinstance(doc, dict) or "markers" not in doc or "dictionary" not in doc:
        raise GfvlaError(f"{path}: needs 'dictionary' (e.g. DICT_4X4_50) and a 'markers' list")
    dictionary = str(doc["dictionary"])
    if not hasattr(cv2.aruco, dictionary):
        raise GfvlaError(
            f"{path}: unknown ArUco dictionary {dictionary!r}; use an OpenCV name such as DICT_4X4_50"
        )
    markers: dict[int, MarkerSpec] = {}
    for k, m in enumerate(doc["markers"] or []):
        where = f"{path}: marker #{k}"
        try:
            mid = int(m["id"])
            size = float(m["size_m"])
            T = np.asarray(m.get("T_entity_marker", np.eye(4).tolist()), dtype=np.float64).reshape(4, 4)
            spec = MarkerSpec(
                mid, str(m["entity"]), str(m.get("kind", "object")), str(m.get("label", m["entity"])), size, T
            )
        except KeyError as exc:
            raise GfvlaError(
                f"{where}: missing key {exc.args[0]!r}; each marker needs id, entity, size_m"
            ) from None
        except (TypeError, ValueError):
            raise GfvlaError(f"{where}: id/size_m must be numbers and T_entity_marker a 4x4 matrix") from None
        if spec.kind not in ("hand", "object"):
            raise GfvlaError(f"{where}: kind {spec.kind!r}; use 'hand' or 'object'")
        if not size > 0:
            raise GfvlaError(f"{where}: size_m must be positive (metres), got {size}")
        if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4) or not np.allclose(
            T[3], [0, 0, 0, 1]
        ):
            raise GfvlaError(
                f"{where}: T_entity_marker is not a rigid transform; give a rotation and a translation"
            )
        if mid in markers:
            raise GfvlaError(f"{where}: id {mid} appears twice; each printed marker needs its own id")
        markers[mid] = spec
    if not markers:
        raise GfvlaError(f"{path}: the 'markers' list is empty; list the markers on the hands and objects")
    return MarkerMap(dictionary, markers, str(path))
