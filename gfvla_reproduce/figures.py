"""Figures of a reproduction run: Exp I accuracy per family, Exp III/IV success per task (own vs new layouts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def exp1_figure(results: dict, path: Path) -> None:
    from lerobot_env_gfvla.tasks import TASKS

    plt = _plt()
    fams: dict[str, list[dict]] = {}
    for r in results["scores"]:
        fams.setdefault(TASKS[r["task"]].family, []).append(r)
    names = list(fams)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for k, (key, label) in enumerate(
        (("gra", "GRA (lenient)"), ("gra_exact", "GRA (frame-exact)"), ("tsa", "TSA"))
    ):
        vals = [np.mean([r[key] for r in fams[n]]) for n in names]
        ax.bar(x + (k - 1) * 0.27, vals, 0.27, label=label)
    ax.axhline(0.95, color="k", lw=0.8, ls="--", label="paper GRA > 0.95")
    ax.set_xticks(x, [n.replace("_", "\n") for n in names], fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_title("Exp I: converted simulated demos against ground truth", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def execution_figure(results: dict, path: Path) -> None:
    plt = _plt()
    ex = results["executions"]
    names = list(ex)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(9, 3.2))
    own = [ex[t]["own"].get("tsr") or 0.0 for t in names]
    new = [ex[t]["new"].get("tsr") or 0.0 for t in names]
    ax.bar(x - 0.2, own, 0.4, label="demo's own layout")
    ax.bar(x + 0.2, new, 0.4, label=f"new layouts ({results['study']['new_layouts']} seeds)")
    ax.axhspan(0.88, 0.92, color="0.8", alpha=0.6, label="paper Exp IV TSR 0.88-0.92")
    ax.set_xticks(x, names, fontsize=7, rotation=30, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("TSR")
    ax.set_title("Exp III / IV: one demo's plan executed by the dual-arm robot", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
