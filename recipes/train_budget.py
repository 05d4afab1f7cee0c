"""Training budgets and the results table of recipes/gfvla_single_hand_move.sh.

    train_budget.py steps CALIBRATION_LOG MINUTES   # prints the step count that fits MINUTES of wall time
    train_budget.py summary WORKDIR RUN [RUN ...]   # prints the markdown table of the runs' evaluations
    train_budget.py plot WORKDIR PNG RUN [RUN ...]  # success with its 95 % interval per run, with its budget
    train_budget.py plot-results RESULTS_JSON TASK PNG  # the same picture from docs/results' JSON, every run of TASK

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


@dataclass(frozen=True)
class Bar:
    """One run as the picture draws it."""

    label: str
    success: float
    ci95: tuple[float, float]
    in_slot: float | None  # share of blocks that ended in their slot (tasks of several blocks), else None
    ours: bool  # a GF-VLA run (coloured), not a baseline
    episodes: int  # held-out seeds it was evaluated on


def bar_of_run(run: Run) -> Bar:
    result = run.result
    placed = [q["ok"] for r in result["runs"] for q in r.get("pose_error_6d") or []]
    several = placed and len(placed) > len(result["runs"])
    return Bar(
        f"{run.name}\n{run.steps} steps, {run.minutes:.1f} min",
        result["success_rate"],
        tuple(result["success_ci95"]),
        sum(map(bool, placed)) / len(placed) if several else None,
        "gfvla" in run.name,
        result["episodes"],
    )


def _entry_name(section: str, entry: dict) -> str:
    """A short name for one entry of a results JSON (docs/results/policies_multistep.json)."""
    if section == "baselines":
        policy = {"act": "ACT", "diffusion": "diffusion"}.get(p := entry["policy"].split(" ", 1)[0], p)
        lr = entry.get("learning_rate")
        lr_text = "?" if lr is None else f"{lr:.0e}".replace("e-0", "e-")
        return f"LeRobot's {policy}, {entry.get('statistics', '?')} statistics, lr {lr_text}"
    if section == "ablations":
        name = f"GF-VLA {entry['ablation']}"
    else:
        name = "GF-VLA, " + ("node tokens" if entry.get("action_plan") == "steps" else "plan bytes")
        if entry.get("action_frame") == "world":
            name += ", world frame"
        name += {"online_engine": ", online-engine data", "distractor": ", +distractor"}.get(section, "")
    if entry.get("train_seed") is not None:
        name += f", training seed {entry['train_seed']}"
    if entry.get("resumed_from_run") or entry.get("resumed"):
        name += ", resumed"
    elif section == "fresh_runs" or entry.get("note", "").startswith("one fresh run"):
        name += ", one fresh run"
    return name


def bars_of_results(results: dict, task: str) -> list[Bar]:
    """Every run of `task` in a results JSON, section by section (GF-VLA's runs, the same runs with other training
    seeds, fresh runs, the baselines, the ablations, then the other sections), each section's runs in the file's
    order."""
    bars = []
    order = ["runs", "training_seeds", "fresh_runs", "baselines", "ablations", "online_engine", "distractor"]
    for section in order + [k for k in results if k not in order]:
        entries = results.get(section)
        if not isinstance(entries, list):
            continue
        for e in entries:
            if not isinstance(e, dict) or e.get("task") != task or "tsr" not in e:
                continue
            blocks = e.get("blocks")
            bars.append(
                Bar(
                    f"{_entry_name(section, e)}\n{e['steps']:,} steps, {e['training_minutes']:.1f} min",
                    e["tsr"],
                    tuple(e["tsr_ci95"]),
                    e["blocks_in_slot"] / blocks if blocks and "blocks_in_slot" in e else None,
                    section != "baselines",
                    len(e["episodes"]),
                )
            )
    if not bars:
        raise SystemExit(f"train_budget: the results JSON has no run of task {task!r}")
    return bars


def plot_bars(bars: list[Bar], task: str, out: Path) -> None:
    """Task success per run (bars, 95 % Wilson intervals as whiskers), each labelled with its steps and wall time;
    for tasks of several blocks also the share of blocks that ended in their slot (diamonds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(7, 0.6 * len(bars) + 1.2), dpi=120)
    drew_slots = False
    for i, bar in enumerate(reversed(bars)):
        p, (lo, hi) = bar.success, bar.ci95
        ax.barh(i, 100 * p, color="tab:blue" if bar.ours else "tab:gray", alpha=0.8)
        ax.errorbar(
            100 * p, i, xerr=[[100 * (p - lo)], [100 * (hi - p)]], fmt="none", ecolor="black", capsize=4
        )
        ax.text(min(100 * hi + 2, 101), i, f"{round(100 * p)} %", va="center", fontsize=8)
        if bar.in_slot is not None:
            ax.plot(100 * bar.in_slot, i, "D", color="tab:orange", ms=6)
            drew_slots = True
    ax.set_yticks(range(len(bars)), [bar.label for bar in reversed(bars)], fontsize=8)
    ax.set_xlim(0, 110)
    seeds = "/".join(map(str, sorted({bar.episodes for bar in bars})))
    ax.set_xlabel(f"task success on {seeds} held-out seeds (%), 95 % interval")
    ax.set_title(f"{task}: same data and seeds, one CPU core per run", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    handles = []
    if any(bar.ours for bar in bars) and not all(bar.ours for bar in bars):
        handles += [
            Patch(color="tab:blue", alpha=0.8, label="GF-VLA"),
            Patch(color="tab:gray", alpha=0.8, label="LeRobot's policies"),
        ]
    if drew_slots:
        handles.append(
            Line2D([], [], marker="D", ls="", color="tab:orange", label="blocks in their slot (%)")
        )
    if handles:  # below the last bar, on room of its own
        ax.set_ylim(-0.6 - 0.5 * len(handles), len(bars) - 0.4)
        ax.legend(handles=handles, loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def plot(work: Path, out: Path, runs: list[str]) -> None:
    read = [read_run(work, n) for n in runs]
    plot_bars([bar_of_run(r) for r in read], read[0].result["task"], out)


def plot_results(results_json: Path, task: str, out: Path) -> None:
    try:
        results = json.loads(results_json.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(
            f"train_budget: {results_json}: not a readable results JSON ({exc}); give the path of one, "
            "e.g. docs/results/policies_multistep.json"
        ) from None
    plot_bars(bars_of_results(results, task), task, out)


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] == "steps":
        print(steps_for(Path(argv[1]).read_text(), float(argv[2])))
        return 0
    if len(argv) >= 3 and argv[0] == "summary":
        print(summary(Path(argv[1]), argv[2:]))
        return 0
    if len(argv) == 4 and argv[0] == "plot-results":
        plot_results(Path(argv[1]), argv[2], Path(argv[3]))
        return 0
    if len(argv) >= 4 and argv[0] == "plot":
        plot(Path(argv[1]), Path(argv[2]), argv[3:])
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
