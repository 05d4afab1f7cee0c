"""SAM2 back-end: object positions from segmentation masks (transformers' `Sam2Model` from a local checkpoint).

The user supplies the checkpoint: a local directory holding a transformers SAM2 model and processor (for
example `facebook/sam2.1-hiera-tiny` saved once with `save_pretrained`); nothing is downloaded at run time.
Which objects to segment is given by one click per object, `prompts={"red_cube": [u, v], ...}` on frame 0 of
`camera`, or a file `<demo>/sam2_prompts.json` = {"camera": "top", "objects": {"red_cube": {"point": [u, v],
"label": "cube"}}}.

Per frame, each object is prompted with the centroid of its previous mask (tracking by re-prompting; a lost
object keeps its last point and is tried again). A mask counts when its predicted IoU >= `min_score`; its 3D
position is the median of its pixels back-projected with depth (registered to RGB), moved to the world with
`T_world_camera`. Depth is required. Masks give no orientation: rows carry roll = pitch = yaw = 0, and the
notes say `orientation_observed: false`. Real accuracy needs real weights; the tests run a tiny random model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gfvla_conversion.perception.base import Detections, PerceptionInput, detections_from_arrays
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity


@dataclass
class Sam2Backend:
    name: str = "sam2"
    checkpoint: str | None = None
    prompts: dict[str, list[float]] = field(default_factory=dict)
    labels: dict[str, str] = field(default_factory=dict)
    camera: str | None = None
    min_score: float = 0.5
    min_pixels: int = 20
    device: str = "cpu"

    def entities(self, source: Path) -> None:
        return None  # the prompts may come from the demo folder and name only what the masks find

    def _load(self):
        if not self.checkpoint:
            raise GfvlaError(
                "sam2 back-end: no checkpoint; pass the option checkpoint=<local dir of a transformers "
                "SAM2 model> (e.g. facebook/sam2.1-hiera-tiny saved with save_pretrained)"
            )
        path = Path(self.checkpoint)
        if not (path / "config.json").is_file():
            raise GfvlaError(
                f"{path}: no SAM2 checkpoint there (config.json missing); point checkpoint at a "
                "directory written by Sam2Model.save_pretrained and Sam2Processor.save_pretrained"
            )
        from transformers import Sam2Model, Sam2Processor

        try:
            model = Sam2Model.from_pretrained(str(path), local_files_only=True).to(self.device).eval()
            processor = Sam2Processor.from_pretrained(str(path), local_files_only=True)
        except (OSError, ValueError) as exc:
            raise GfvlaError(
                f"{path}: cannot load the SAM2 checkpoint ({str(exc).splitlines()[0]}); "
                "save model and processor there again"
            ) from None
        return model, processor

    def _prompts(self, folder: Path) -> tuple[str | None, dict[str, list[float]], dict[str, str]]:
        if self.prompts:
            return self.camera, dict(self.prompts), dict(self.labels)
        path = folder / "sam2_prompts.json"
        if not path.exists():
            raise GfvlaError(
                f"{folder}: no prompts for sam2; pass prompts={{entity: [u, v]}} or write {path.name}"
            )
        try:
            doc = json.loads(path.read_text())
            objs = doc["objects"]
            return (
                doc.get("camera", self.camera),
                {k: list(map(float, v["point"])) for k, v in objs.items()},
                {k: str(v.get("label", k)) for k, v in objs.items()},
            )
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise GfvlaError(
                f"{path}: needs {{'camera': ..., 'objects': {{name: {{'point': [u, v]}}}}}}"
            ) from None

    def detect(self, inp: PerceptionInput) -> Detections:
        import torch

        cam, prompts, labels = self._prompts(inp.source)
        cam = cam or next(iter(inp.cameras))
        if cam not in inp.cameras:
            raise GfvlaError(f"{inp.source}: no camera {cam!r} for sam2; cameras are {list(inp.cameras)}")
        if cam not in inp.depth:
            raise GfvlaError(f"{inp.source}/cameras/{cam}: sam2 needs depth/ to place mask centroids in 3D")
        calib = inp.calibration.get(cam)
        if calib is None:
            raise GfvlaError(f"{inp.source}/cameras/{cam}: no calibration.json; sam2 needs the intrinsics")
        model, processor = self._load()
        names = list(prompts)
        n, e = inp.num_frames, len(names)
        pos = np.full((n, e, 3), np.nan)
        ori = np.full((n, e, 3), np.nan)
        conf = np.zeros((n, e))
        points = np.array([prompts[k] for k in names], dtype=np.float64)
        for i, (rgb, d) in enumerate(zip(inp.cameras[cam], inp.depth[cam])):
            if i >= n:
                break
            # A writable copy: the frame may be read-only (PerceptionInput), and torch warns on those.
            batch = processor(
                images=np.array(rgb),
                input_points=[[[p.tolist()] for p in points]],
                input_labels=[[[1] for _ in names]],
                return_tensors="pt",
            ).to(self.device)
            with torch.no_grad():
                out = model(**batch, multimask_output=False)
            masks = processor.post_process_masks(out.pred_masks.cpu(), batch["original_sizes"].cpu())[0][
                :, 0
            ].numpy()
            scores = out.iou_scores.cpu().numpy().reshape(e)
            depth_m = d.astype(np.float64) * calib.depth_scale_m
            for j in range(e):
                ys, xs = np.nonzero(masks[j] & (depth_m > 0))
                if scores[j] < self.min_score or len(xs) < self.min_pixels:
                    continue
                pts = backproject(xs, ys, depth_m[ys, xs], calib)
                p_cam = np.median(pts, axis=0)
                pos[i, j] = (calib.world_from_camera(f"{inp.source}/cameras/{cam}") @ np.append(p_cam, 1.0))[
                    :3
                ]
                ori[i, j] = 0.0
                conf[i, j] = float(np.clip(scores[j], 0.0, 1.0))
                points[j] = [xs.mean(), ys.mean()]
        ents = [Entity(k, "object", labels.get(k, k)) for k in names]
        notes = {
            "perception": self.name,
            "sam2": {"checkpoint": str(self.checkpoint), "camera": cam, "orientation_observed": False},
        }
        return detections_from_arrays(ents, inp.fps, pos, ori, conf, str(inp.source), notes=notes)


def backproject(xs: np.ndarray, ys: np.ndarray, z: np.ndarray, calib) -> np.ndarray:
    """Camera-frame 3D points of pixels (xs, ys) at depth z (distortion removed when the calibration has one)."""
    if any(calib.distortion):
        import cv2

        uv = np.stack([xs, ys], axis=1).astype(np.float64).reshape(-1, 1, 2)
        nx, ny = cv2.undistortPoints(uv, calib.K, np.asarray(calib.distortion)).reshape(-1, 2).T
    else:
        nx, ny = (xs - calib.cx) / calib.fx, (ys - calib.cy) / calib.fy
    return np.stack([nx * z, ny * z, z], axis=1)
