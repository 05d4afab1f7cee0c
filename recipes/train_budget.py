"""Training budgets and the results table of recipes/gfvla_single_hand_move.sh.

    train_budget.py steps CALIBRATION_LOG MINUTES   # prints the step count that fits MINUTES of wall time
    train_budget.py summary WORKDIR RUN [RUN ...]   # prints the markdown table of the runs' evaluations
    train_budget.py plot WORKDIR PNG RUN [RUN ...]  # success with its 95 % interval per run, with its budget

`steps` reads the time stamps lerobot-train logs at steps 100 and 300 of a calibration run (log_freq 100) and
scales: wall time per step as measured, data loading and logging included (lerobot-train's own updt_s + data_s
leave part of the loop out). "blocks in their slot" counts, over all episodes,
the blocks that end within the task's tolerance of their goal (a multi-step task's partial progress; TSR is the
strict figure). `summary` reads WORKDIR/eval_RUN.json (gfvla sim eval-policy), steps_RUN and
train_RUN.seconds.
"""

from __future__ import annotations

import json
import re
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

LOGGED = re.compile(r"INFO (\d{4}-\d\d-\d\d \d\d:\d\d:\d\d) \S+ step:(\d+)(K?) ")


def seconds_per_step(log: str) -> float:
    stamps = {}
    for stamp, step, thousand in LOGGED.findall(log):
        n = int(step) * (1000 if thousand else 1)
        stamps[n] = datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S")
    if 100 not in stamps or 300 not in stamps:
        raise SystemExit(
            "train_budget: the calibration log has no step 100 and step 300 lines; run lerobot-train "
            "with --steps=300 --log_freq=100"
        )
    return max((stamps[300] - stamps[100]).total_seconds(), 1.0) / 200


def steps_for(log: str, minutes: float) -> int:
    return max(10, int(minutes * 60 / seconds_per_step(log)))


def _pct(x: float | None, digits: int = 0) -> str:
    return "-" if x is None else f"{100 * x:.{digits}f} %"


@dataclass(frozen=True)
class Run:
    """One run of the recipe as its files in WORKDIR hold it."""

    name: str
    steps: str
    minutes: float
    result: dict  # gfvla sim eval-policy's JSON


def read_run(work: Path, name: str) -> Run:
    return Run(
        name,
        (work / f"steps_{name}").read_text().strip(),
        int((work / f"train_{name}.seconds").read_text()) / 60,
        json.loads((work / f"eval_{name}.json").read_text()),
    )


def summary(work: Path, runs: list[str]) -> str:
    rows = [
        "| run | steps | training | TSR | 95 % interval | GSR | PSR | 6DPE position, mean / median "
        "| blocks in their slot | plans not parsed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in (read_run(work, name) for name in runs):
        result = run.result
        wins = sum(bool(r["success"]) for r in result["runs"])
        lo, hi = result["success_ci95"]
        pe = result["pose_error_6d"]
        pose = (
            "-"
            if pe["pos_m_mean"] is None
            else f"{1000 * pe['pos_m_mean']:.0f} / {1000 * pe['pos_m_median']:.1f} mm"
        )
        placed = [
            (sum(bool(p["ok"]) for p in r["pose_error_6d"]), len(r["pose_error_6d"]))
            for r in result["runs"]
            if r.get("pose_error_6d")
        ]
        slots = "-" if not placed else f"{sum(a for a, _ in placed)} of {sum(n for _, n in placed)}"
        info = result.get("plan_info")
        plans = "-" if info is None else f"{info['parse_failures']} of {info['generated']}"
        rows.append(
            f"| {run.name} | {run.steps} | {run.minutes:.1f} min | {wins}/{result['episodes']} | {_pct(lo, 1)} to "
            f"{_pct(hi, 1)} | {_pct(result['gsr'])} | {_pct(result['psr'])} | {pose} | {slots} | {plans} |"
        )
    return "\n".join(rows)


def plot(work: Path, out: Path, runs: list[str]) -> None:
    """Task success per run (bars, 95 % Wilson intervals as whiskers), each labelled with its steps and wall time;
    for tasks of several blocks also the share of blocks that ended in their slot (diamonds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [
        (f"{r.name}\n{r.steps} steps, {r.minutes:.1f} min", r.result)
        for r in (read_run(work, n) for n in runs)
    ]
    fig, ax = plt.subplots(figsize=(7, 0.6 * len(rows) + 1.2), dpi=120)
    drew_slots = False
    for i, (label, result) in enumerate(reversed(rows)):
        p, (lo, hi) = result["success_rate"], result["success_ci95"]
        ax.barh(i, 100 * p, color="tab:blue" if "gfvla" in label else "tab:gray", alpha=0.8)
        ax.errorbar(
            100 * p, i, xerr=[[100 * (p - lo)], [100 * (hi - p)]], fmt="none", ecolor="black", capsize=4
        )
        ax.text(min(100 * hi + 2, 101), i, f"{round(100 * p)} %", va="center", fontsize=8)
        placed = [q["ok"] for r in result["runs"] for q in r.get("pose_error_6d") or []]
        if placed and len(placed) > len(result["runs"]):  # several blocks per episode: partial progress too
            ax.plot(100 * sum(map(bool, placed)) / len(placed), i, "D", color="tab:orange", ms=6)
            drew_slots = True
    ax.set_yticks(range(len(rows)), [label for label, _ in reversed(rows)], fontsize=8)
    ax.set_xlim(0, 110)
    ax.set_xlabel(f"task success on {rows[0][1]['episodes']} held-out seeds (%), 95 % interval")
    ax.set_title(f"{rows[0][1]['task']}: same data and seeds, one CPU core per run", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    if drew_slots:
        ax.plot([], [], "D", color="tab:orange", label="blocks in their slot (%)")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] == "steps":
        print(steps_for(Path(argv[1]).read_text(), float(argv[2])))
        return 0
    if len(argv) >= 3 and argv[0] == "summary":
        print(summary(Path(argv[1]), argv[2:]))
        return 0
    if len(argv) >= 4 and argv[0] == "plot":
        plot(Path(argv[1]), Path(argv[2]), argv[3:])
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
