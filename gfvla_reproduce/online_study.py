"""The online engine measured beside the offline one on the synthetic scenarios: frame-exact and lenient GRA,
TSA, whether the plan is right, and per-transition latency (`gfvla example` prints it; docs/engine.md, "Online").

Settings: the offline engine (centred windows, boundary refinement), the online engine at lookahead 0 (what
the env shows a policy: `recipes/engine_online.yaml`), at 0.1 s (the latency the online goal allows) and at
0.2 s, and the paper's state machine on trailing windows (`recipes/engine_causal_window.yaml`), the windowed
baseline.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.evaluation import TransitionShifts, boundary_shifts, evaluate, merge_shifts
from gfvla_data.graphs import build_graphs
from gfvla_data.online import online_config
from gfvla_data.pipeline import analyze
from gfvla_data.text_table import Column, render_table
from gfvla_reproduce.synthetic import SyntheticDemo

GOAL_LOOKAHEAD_S = 0.1  # the online goal: frame-exact GRA >= 0.93 with a median latency of at most 0.1 s
LOOKAHEAD_S = 0.2


def settings(fps: float = 30.0) -> list[tuple[str, EngineConfig]]:
    causal = dataclasses.replace(
        EngineConfig(), window_mode="causal", confirm_eoo_by_release=False, refine_boundaries=False
    )
    goal, ahead = int(round(GOAL_LOOKAHEAD_S * fps)), int(round(LOOKAHEAD_S * fps))
    return [
        ("offline", EngineConfig()),
        ("online", online_config()),
        (f"online +{goal}", online_config(lookahead_frames=goal)),
        (f"online +{ahead}", online_config(lookahead_frames=ahead)),
        ("causal windows", causal),
    ]


@dataclass(frozen=True)
class SettingScores:
    """One setting over a demo set: means per scenario and over scenarios, pooled transition shifts."""

    name: str
    per_scenario: dict[str, dict[str, float]]  # scenario -> gra_exact, gra, tsa, plan_right (fractions)
    # plan_right: the plan's steps (node, side, object) and every subtask's hand, block and target as the truth
    mean: dict[str, float]
    shifts: dict[str, TransitionShifts]

    def latency(self) -> tuple[float | None, float | None]:
        """Median and 90th percentile of the signed shift (+ = late) of every matched transition, frames."""
        every = [d for ts in self.shifts.values() for d in ts.shifts]
        if not every:
            return None, None
        return float(np.median(every)), float(np.percentile(every, 90))

    def to_dict(self) -> dict:
        median, p90 = self.latency()
        return {
            "name": self.name,
            "per_scenario": self.per_scenario,
            "mean": self.mean,
            "latency_frames": {"median": median, "p90": p90},
            "transitions": {k: ts.to_dict() for k, ts in self.shifts.items()},
        }


def _targets(analysis) -> list[tuple[str, str, str | None]]:
    return sorted((s.hand, s.object, s.target or "") for s in analysis.segmentation.subtasks)


def _truth_targets(demo: SyntheticDemo) -> list[tuple[str, str, str | None]]:
    return sorted((s["hand"], s["object"], s["target"] or "") for s in demo.truth_subtasks)


def score_settings(
    demos: Sequence[SyntheticDemo], chosen: Sequence[tuple[str, EngineConfig]]
) -> list[SettingScores]:
    """Every setting on every demo (several seeds of a scenario share its name)."""
    truths = [build_graphs(d.truth_tracks, d.truth_labels) for d in demos]
    out = []
    for name, cfg in chosen:
        per: dict[str, list[tuple[float, float, float, float]]] = {}
        shifts = []
        for demo, truth in zip(demos, truths):
            a = analyze(demo.tracks, cfg, demo.instruction)
            s = evaluate(a, truth, demo.truth_subtasks, demo.truth_plan)
            right = float(a.plan.step_keys() == list(demo.truth_plan) and _targets(a) == _truth_targets(demo))
            per.setdefault(demo.name, []).append((s.gra_exact, s.gra, s.tsa, right))
            shifts.append(boundary_shifts(a.graphs, truth, a.features.window))
        keys = ("gra_exact", "gra", "tsa", "plan_right")
        per_scenario = {sc: dict(zip(keys, np.mean(v, axis=0).tolist())) for sc, v in per.items()}
        mean = {k: float(np.mean([r[k] for r in per_scenario.values()])) for k in keys}
        out.append(SettingScores(name, per_scenario, mean, merge_shifts(shifts)))
    return out


def format_settings(scores: Sequence[SettingScores]) -> str:
    """Frame-exact GRA per scenario, one column per setting, then the means, TSA, plans and latency."""
    cols = [Column("scenario")] + [Column(s.name, ">") for s in scores]
    scenarios = list(scores[0].per_scenario)
    rows = [[sc] + [f"{s.per_scenario[sc]['gra_exact']:.3f}" for s in scores] for sc in scenarios]
    rows.append(["GRA exact, mean"] + [f"{s.mean['gra_exact']:.3f}" for s in scores])
    rows.append(["GRA (half window)"] + [f"{s.mean['gra']:.3f}" for s in scores])
    rows.append(["TSA"] + [f"{s.mean['tsa']:.3f}" for s in scores])
    n = sum(1 for _ in scenarios)
    rows.append(["plans right"] + [f"{s.mean['plan_right'] * n:.1f}/{n}" for s in scores])

    def lat(s: SettingScores) -> str:
        median, p90 = s.latency()
        return "-" if median is None else f"{median:+.0f} / {p90:+.0f}"

    rows.append(["latency med/p90"] + [lat(s) for s in scores])
    return "\n".join(render_table(cols, rows))


def format_latency(score: SettingScores) -> str:
    """Per kind of transition: count, missed, median and 90th percentile of the signed shift (+ = late)."""
    cols = [Column("transition"), Column("count", ">"), Column("missed", ">"), Column("median", ">")]
    cols.append(Column("p90", ">"))
    rows = []
    for kind, ts in score.shifts.items():
        if ts.shifts:
            med, p90 = f"{np.median(ts.shifts):+.1f}", f"{np.percentile(ts.shifts, 90):+.1f}"
        else:
            med = p90 = "-"
        rows.append([kind, str(len(ts.shifts)), str(ts.missed), med, p90])
    return "\n".join(render_table(cols, rows))
