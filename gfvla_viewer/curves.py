"""The paper figure's input from a converted dataset: `FigureCurves` via `plotting.curves_from_arrays`, the
same function `gfvla graph --plot` feeds from an `Analysis` (one code path for drawing)."""

from __future__ import annotations

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_viewer.columns import defined, gf_context
from gfvla_viewer.plotting import FigureCurves, curves_from_arrays
from gfvla_viewer.reader import Episode


def curves_from_episode(ep: Episode, title: str = "") -> FigureCurves:
    if not ep.has_gfvla():
        raise GfvlaError(
            f"{ep.meta.root}: episode {ep.index} has no gf.* columns; convert the source with "
            "'gfvla convert' to get the information curves"
        )
    ctx = gf_context(ep)
    t = ep.num_frames
    h_all, o_all = len(ctx.hands), len(ctx.objects)
    # Only the entities of this episode, in roster order (the rest is padding).
    hk = [k for k, h in enumerate(ctx.hands) if h in ctx.present]
    ok = [o for o, n in enumerate(ctx.objects) if n in ctx.present]
    remap = np.full(o_all + 1, -1, np.int64)
    remap[ok] = np.arange(len(ok))

    def ho(key):
        return defined(ep.vectors[key]).reshape(t, h_all, o_all)[:, hk][:, :, ok]

    def oo(key):
        return defined(ep.vectors[key]).reshape(t, o_all, o_all)[:, ok][:, :, ok]

    rel = ep.vectors["gf.relation"].reshape(t, h_all, 4)[:, hk]
    names = [ctx.hands[k] for k in hk] + [ctx.objects[o] for o in ok]
    cfg = ctx.config
    fps = ctx.segments.get("fps") or ep.meta.fps
    return curves_from_arrays(
        ep.timestamp - ep.timestamp[0],
        names,
        list(range(len(hk))),
        list(range(len(hk), len(names))),
        ho("gf.mi"),
        ho("gf.ho_distance"),
        oo("gf.oo_distance"),
        oo("gf.oo_distance_entropy"),
        rel[:, :, 0],
        remap[rel[:, :, 1]],
        rel[:, :, 2],
        remap[rel[:, :, 3]],
        mi_threshold=cfg.get("mi_threshold", 0.05),
        ho_distance_m=cfg.get("ho_distance_m", 0.15),
        oo_distance_m=cfg.get("oo_distance_m", 0.2),
        title=title or ctx.plan.get("task", ""),
        subtasks=[
            (s["start_frame"] / fps, s["end_frame"] / fps, s.get("description", ""))
            for s in ctx.segments.get("subtasks", [])
        ],
    )
