"""How much each default that departs from the paper's literal rules changes accuracy.

Runs the synthetic set of `make example` (every scenario, 2 mm noise, 1 % dropped entity-frames) with the
defaults, with each departure switched back to the paper's rule alone, and with all of them
(`recipes/engine_paper_literal.yaml`), and prints mean GRA (lenient and frame-exact), TSA, PC and OA:

    python -m gfvla_reproduce.ablation [--seeds 3]
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.evaluation import evaluate
from gfvla_data.graphs import build_graphs
from gfvla_data.pipeline import analyze
from gfvla_reproduce.synthetic import SCENARIOS, make_demo

NOISE_M = 0.002
DROP_RATE = 0.01
PAPER_RULES = {
    "smoothing_samples": 1,
    "deadband_m": 0.0,
    "confirm_eoo_by_release": False,
    "rigid_coupling": False,
    "refine_boundaries": False,
    "eoo_partner": "nearest",
    "eoo_partner_stays": False,
}
"""The defaults that depart from the paper, each with the paper's (literal) value."""


@dataclass
class AblationRow:
    setting: str
    gra: float
    gra_exact: float
    tsa: float
    pc: float
    oa: float


def score_config(config: EngineConfig, seeds: int, scenarios=SCENARIOS) -> dict[str, float]:
    """Mean scores over scenarios (each the mean over `seeds` demos)."""
    per_scenario = []
    for scenario in scenarios:
        rows = []
        for seed in range(seeds):
            demo = make_demo(scenario, seed=seed, noise_m=NOISE_M, drop_rate=DROP_RATE)
            truth = build_graphs(demo.truth_tracks, demo.truth_labels)
            rows.append(evaluate(analyze(demo.tracks, config), truth, demo.truth_subtasks, demo.truth_plan))
        per_scenario.append(
            {
                k: float(np.mean([getattr(r, k) for r in rows]))
                for k in ("gra", "gra_exact", "tsa", "pc", "oa")
            }
        )
    return {k: float(np.mean([s[k] for s in per_scenario])) for k in per_scenario[0]}


def run_ablation(seeds: int = 3) -> list[AblationRow]:
    base = EngineConfig()
    settings = [("defaults", base)]
    for name, literal in PAPER_RULES.items():
        settings.append((f"{name}={literal}", dataclasses.replace(base, **{name: literal})))
    settings.append(("paper literal (all of the above)", dataclasses.replace(base, **PAPER_RULES)))
    return [AblationRow(label, **score_config(cfg, seeds)) for label, cfg in settings]


def format_rows(rows: list[AblationRow]) -> str:
    head = f"{'setting':36s}{'GRA':>8s}{'exact':>8s}{'TSA':>8s}{'PC':>8s}{'OA':>8s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.setting:36s}{r.gra:8.3f}{r.gra_exact:8.3f}{r.tsa:8.3f}{r.pc:8.3f}{r.oa:8.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m gfvla_reproduce.ablation", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--seeds", type=int, default=3, help="demos per scenario (default 3, as make example)")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds {args.seeds}: must be at least 1")
    print(
        f"{len(SCENARIOS)} scenarios x {args.seeds} seeds, noise {NOISE_M * 1000:g} mm, {DROP_RATE:.0%} "
        "dropped"
    )
    print(format_rows(run_ablation(args.seeds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
