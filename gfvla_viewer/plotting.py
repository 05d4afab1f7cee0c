"""The paper's figure for one demo: HO mutual information and distance, OO distance entropy and distance, and
a coloured segmentation bar per hand.

One code path for every source: `FigureCurves` is built either from an `Analysis` (`curves_from_analysis`,
used by `gfvla graph --plot`) or from a converted dataset's columns (the viewer's `gfvla plot`), then
`plot_figure` draws it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gfvla_data.interactions import NONE, runs_of
from gfvla_data.palette import RELATION_COLORS, RELATION_LABELS, hand_object_color, pair_color

BAR_LABEL_MIN_FRACTION = 0.08  # a segment narrower than this share of the time axis is not labelled


@dataclass
class FigureCurves:
    time: np.ndarray  # (T,) seconds
    ho: list[tuple[str, np.ndarray, np.ndarray]]  # (label "hand-object", MI (T,), distance (T,))
    oo: list[
        tuple[str, np.ndarray, np.ndarray]
    ]  # (label "object-object", distance entropy (T,), distance (T,))
    bars: list[tuple[str, np.ndarray, np.ndarray]]  # (hand, HO relation code (T,), OO relation code (T,))
    mi_threshold: float = 0.05
    ho_distance_m: float = 0.15
    oo_distance_m: float = 0.2
    title: str = ""
    subtasks: list[tuple[float, float, str]] = field(default_factory=list)  # (start_s, end_s, description)
    ho_colors: list[str] = field(
        default_factory=list
    )  # one per `ho` curve: its hand's hue (gfvla_data.palette)
    oo_colors: list[str] = field(default_factory=list)  # one per `oo` curve


def curves_from_arrays(
    time,
    names,
    hands,
    objects,
    ho_mi,
    ho_distance,
    oo_distance,
    oo_entropy,
    ho_relation,
    ho_object,
    oo_relation,
    oo_object,
    *,
    mi_threshold=0.05,
    ho_distance_m=0.15,
    oo_distance_m=0.2,
    title="",
    subtasks=None,
) -> FigureCurves:
    """Pick the curves worth showing: every (hand, object) pair that ever had an HO relation, and every
    (manipulated, other) object pair that ever had an OO relation; fall back to the nearest pairs when a demo
    has no interaction at all. Array shapes follow `InfoFeatures` / `FrameLabels` (T first)."""
    h_count, o_count = len(hands), len(objects)
    ho_pairs, oo_pairs = [], []
    for k in range(h_count):
        for o in np.unique(ho_object[:, k][ho_relation[:, k] != NONE]):
            ho_pairs.append((k, int(o)))
            others = oo_object[:, k][(oo_relation[:, k] != NONE) & (ho_object[:, k] == o)]
            for b in np.unique(others):
                pair = tuple(sorted((int(o), int(b))))
                if pair not in oo_pairs:
                    oo_pairs.append(pair)
    if not ho_pairs and h_count and o_count:
        k, o = np.unravel_index(
            np.nanargmin(np.nan_to_num(np.nanmin(ho_distance, axis=0), nan=np.inf)), (h_count, o_count)
        )
        ho_pairs.append((int(k), int(o)))
    ho = [
        (f"{names[hands[k]]} - {names[objects[o]]}", ho_mi[:, k, o], ho_distance[:, k, o])
        for k, o in ho_pairs
    ]
    oo = [
        (f"{names[objects[a]]} - {names[objects[b]]}", oo_entropy[:, a, b], oo_distance[:, a, b])
        for a, b in oo_pairs
    ]
    bars = [(names[hands[k]], ho_relation[:, k], oo_relation[:, k]) for k in range(h_count)]
    # The same colours as the viewer: the shade follows the object's place in the episode, not in this selection.
    ho_colors = [hand_object_color(names[hands[k]], k, o) for k, o in ho_pairs]
    all_pairs = [(a, b) for a in range(o_count) for b in range(a + 1, o_count)]
    oo_colors = [pair_color(all_pairs.index(p)) for p in oo_pairs]
    return FigureCurves(
        time=np.asarray(time),
        ho=ho,
        oo=oo,
        bars=bars,
        mi_threshold=mi_threshold,
        ho_distance_m=ho_distance_m,
        oo_distance_m=oo_distance_m,
        title=title,
        subtasks=list(subtasks or []),
        ho_colors=ho_colors,
        oo_colors=oo_colors,
    )


def curves_from_analysis(analysis, title: str = "") -> FigureCurves:
    a, f, lab, cfg = analysis, analysis.features, analysis.labels, analysis.config
    fps = a.segmentation.fps
    return curves_from_arrays(
        a.tracks.timestamp - a.tracks.timestamp[0],
        a.tracks.names,
        f.hands,
        f.objects,
        f.ho_mi,
        f.ho_distance,
        f.oo_distance,
        f.oo_distance_entropy,
        lab.ho_relation,
        lab.ho_object,
        lab.oo_relation,
        lab.oo_object,
        mi_threshold=cfg.mi_threshold,
        ho_distance_m=cfg.ho_distance_m,
        oo_distance_m=cfg.oo_distance_m,
        title=title or a.plan.task,
        subtasks=[(s.start_frame / fps, s.end_frame / fps, s.description) for s in a.segmentation.subtasks],
    )


def plot_figure(curves: FigureCurves, path: str | Path, dpi: int = 110) -> Path:
    """Draw the figure to a PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    path = Path(path)
    t = curves.time
    n_bars = max(1, len(curves.bars))
    fig, axes = plt.subplots(
        5,
        1,
        figsize=(11, 9.5),
        sharex=True,
        gridspec_kw={"height_ratios": [1.2, 1.0, 1.2, 1.0, 0.35 * 2 * n_bars]},
    )
    ax_mi, ax_hd, ax_ent, ax_od, ax_bar = axes
    for i, (label, mi, dist) in enumerate(curves.ho):
        color = curves.ho_colors[i] if i < len(curves.ho_colors) else None
        ax_mi.plot(t, mi, lw=1.6, label=label, color=color)
        ax_hd.plot(t, dist, lw=1.6, label=label, color=color)
    ax_mi.axhline(curves.mi_threshold, color="k", ls="--", lw=0.8, label=f"threshold {curves.mi_threshold}")
    ax_mi.set_ylabel("HO mutual\ninformation (nats)")
    ax_hd.axhline(curves.ho_distance_m, color="k", ls="--", lw=0.8, label=f"d_th {curves.ho_distance_m} m")
    ax_hd.set_ylabel("HO distance (m)")
    for i, (label, ent, dist) in enumerate(curves.oo):
        color = curves.oo_colors[i] if i < len(curves.oo_colors) else None
        ax_ent.plot(t, ent, lw=1.6, label=label, color=color)
        ax_od.plot(t, dist, lw=1.6, label=label, color=color)
    if not curves.oo:
        for ax in (ax_ent, ax_od):
            ax.text(
                0.5,
                0.5,
                "no object-object interaction",
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="0.5",
            )
    ax_ent.set_ylabel("OO distance\nentropy (nats)")
    ax_od.axhline(curves.oo_distance_m, color="k", ls="--", lw=0.8, label=f"d_oo {curves.oo_distance_m} m")
    ax_od.set_ylabel("OO distance (m)")
    for ax in (ax_mi, ax_hd, ax_ent, ax_od):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8, ncol=2, framealpha=0.85)
        for s, e, _ in curves.subtasks:
            ax.axvspan(s, e, color="0.85", alpha=0.35, lw=0)

    # Segmentation bar: per hand one HO row and one OO row, coloured by relation.
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    yticks, ylabels = [], []
    row = 0
    for hand, ho_codes, oo_codes in curves.bars:
        for kind, codes in (("HO", ho_codes), ("OO", oo_codes)):
            for s, e, c in runs_of(codes):
                if c == NONE:
                    continue
                ax_bar.barh(
                    row, (e - s) * dt, left=t[s], height=0.8, color=RELATION_COLORS[c], edgecolor="none"
                )
                if (e - s) * dt > BAR_LABEL_MIN_FRACTION * (t[-1] - t[0] + dt):  # room for the word
                    ax_bar.text(
                        t[s] + (e - s) * dt / 2,
                        row,
                        RELATION_LABELS[c],
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white",
                        fontweight="bold",
                    )
            yticks.append(row)
            ylabels.append(f"{hand} {kind}")
            row += 1
    ax_bar.set_yticks(yticks, ylabels, fontsize=8)
    ax_bar.set_ylim(-0.6, max(row, 1) - 0.4)
    ax_bar.invert_yaxis()
    ax_bar.set_xlabel("time (s)")
    fig.legend(
        handles=[Patch(color=RELATION_COLORS[c], label=RELATION_LABELS[c]) for c in RELATION_LABELS],
        loc="lower center",
        ncol=4,
        fontsize=8,
        frameon=False,
    )
    for i, (s, e, desc) in enumerate(curves.subtasks):  # staggered so that simultaneous subtasks stay legible
        ax_mi.annotate(
            desc,
            xy=((s + e) / 2, 1.02 + 0.14 * (i % 2)),
            xycoords=("data", "axes fraction"),
            ha="center",
            va="bottom",
            fontsize=8,
            color="0.25",
        )
    if curves.title:
        fig.suptitle(curves.title, fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path
