"""Entities that perception (or a pose stream) found on too few frames: a warning per episode and entity.

A block found on half the frames still converts, but its relations and the segmentation built on them fall
apart (at 320x240 a block found on 48 % of frames took TSA to 0.00), so the run says so: in the console after
the summary, and as `low_detection` in `<out>.report.json`.
"""

from __future__ import annotations

LOW_DETECTION = 0.8  # fraction of frames an entity must be found on


def low_detection(converted: list[dict], threshold: float = LOW_DETECTION) -> list[dict]:
    """[{index, source, entity, rate}] for every converted source's entity found on fewer than `threshold` of
    its frames, by source then entity order (`converted`: the manifests' entries, each with `detection_rate`)."""
    out = []
    for c in sorted(converted, key=lambda d: d["index"]):
        for entity, rate in (c.get("detection_rate") or {}).items():
            if rate < threshold:
                out.append(
                    {"index": c["index"], "source": c["source"], "entity": entity, "rate": float(rate)}
                )
    return out


def warning_lines(rows: list[dict], threshold: float = LOW_DETECTION) -> list[str]:
    return [
        f"warning: {r['source']}: {r['entity']} found on {100 * r['rate']:.0f} % of frames (< "
        f"{100 * threshold:.0f} %); its relations and segments are unreliable: check its markers, the "
        "camera resolution and lighting, or the object's topic"
        for r in rows
    ]
