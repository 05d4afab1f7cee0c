"""Markdown tables of a reproduction run, the paper's figure beside ours, with the conditions stated."""

from __future__ import annotations

import numpy as np

from gfvla_reproduce.cells import number as _f
from gfvla_reproduce.study import PAPER


def _mean(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else None


def _family(task: str) -> str:
    from lerobot_env_gfvla.tasks import TASKS

    return TASKS[task].family


def conditions(results: dict) -> str:
    s = results["study"]
    perception = (
        "exact (the recordings' tracks given to the `tracks` back-end)"
        if s["perception"] == "exact"
        else f"ArUco markers in {s['width']}x{s['height']} RGB-D video"
    )
    return (
        f"Conditions: simulated MuJoCo block world, scripted human demonstrations ({s['demos_per_task']} per "
        "task, "
        f"30 fps), perception {perception}, the rule planner (no LLM), the scripted pick/place skills driven "
        "by "
        f"the behaviour tree, {s['new_layouts']} new layouts (seeds {s['layout_seed0']}..) per task, "
        "ablations in "
        f"the first {s['ablation_layouts']} of them; "
        f"paper: real dual-arm hardware and human RGB-D videos."
    )


def exp1(results: dict) -> str:
    rows = results["scores"]
    fams: dict[str, list[dict]] = {}
    for r in rows:
        fams.setdefault(_family(r["task"]), []).append(r)
    out = [
        "| family | episodes | GRA (lenient) | GRA (frame-exact) | TSA | detection | paper GRA | paper TSA |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for fam, rs in fams.items():
        out.append(
            f"| {fam} | {len(rs)} | {_f(_mean(rs, 'gra'))} | {_f(_mean(rs, 'gra_exact'))} | "
            f"{_f(_mean(rs, 'tsa'))} | {_f(_mean(rs, 'detection_rate'))} | | |"
        )
    out.append(
        f"| **all** | {len(rows)} | {_f(_mean(rows, 'gra'))} | {_f(_mean(rows, 'gra_exact'))} | "
        f"{_f(_mean(rows, 'tsa'))} | {_f(_mean(rows, 'detection_rate'))} | {PAPER['gra']} | {PAPER['tsa']} |"
    )
    return "\n".join(out)


def exp2(results: dict) -> str:
    rows = results["scores"]
    ex = results["executions"]
    fams: dict[str, list[dict]] = {}
    for r in rows:
        fams.setdefault(_family(r["task"]), []).append(r)
    out = [
        "| family | episodes | PC | OA (Kendall tau, [0, 1]) | VC (verify vs the task's own check) |",
        "|---|---|---|---|---|",
    ]
    all_checks = []
    for fam, rs in fams.items():
        checks = [
            tuple(v)
            for t, e in ex.items()
            if _family(t) == fam
            for r in e["runs"]
            for v in r["verifications"]
        ]
        all_checks += checks
        vc = float(np.mean([a == b for a, b in checks])) if checks else None
        out.append(
            f"| {fam} | {len(rs)} | {_f(_mean(rs, 'pc'))} | {_f(_mean(rs, 'oa'))} | {_f(vc)} ({len(checks)} "
            "checks) |"
        )
    vc = float(np.mean([a == b for a, b in all_checks])) if all_checks else None
    out.append(
        f"| **all** | {len(rows)} | {_f(_mean(rows, 'pc'))} | {_f(_mean(rows, 'oa'))} | {_f(vc)} "
        f"({len(all_checks)} checks) |"
    )
    return "\n".join(out)


def exp3(results: dict, tasks: list[str]) -> str:
    out = [
        "| task | family | runs | GSR | PSR | mean pos. error (mm) | mean rot. error (deg) | TSR |",
        "|---|---|---|---|---|---|---|---|",
    ]
    pooled = []
    for t in tasks:
        e = results["executions"].get(t)
        if not e:
            continue
        runs = e["runs"]
        pooled += runs
        s = _pooled(runs)
        out.append(
            f"| `{t}` | {_family(t)} | {len(runs)} | {_f(s['gsr'])} | {_f(s['psr'])} | {_f(s['pos'], 1)} | "
            f"{_f(s['rot'], 2)} | {_f(s['tsr'])} |"
        )
    s = _pooled(pooled)
    out.append(
        f"| **all** | | {len(pooled)} | {_f(s['gsr'])} | {_f(s['psr'])} | {_f(s['pos'], 1)} | "
        f"{_f(s['rot'], 2)} | {_f(s['tsr'])} |"
    )
    out.append(f"| paper | | | {PAPER['gsr']} | {PAPER['psr']} | | | {PAPER['tsr']} |")
    return "\n".join(out)


def _pooled(runs: list[dict]) -> dict:
    """GSR / PSR as successes over attempts pooled over runs; pose errors as means over goal blocks."""
    grasps = [g for r in runs for g in [r["gsr"]] if g is not None]
    places = [p for r in runs for p in [r["psr"]] if p is not None]
    pos = [p["pos_err_m"] * 1000 for r in runs for p in r["pose_error_6d"]]
    rot = [p["rot_err_deg"] for r in runs for p in r["pose_error_6d"] if p["rot_err_deg"] is not None]
    return {
        "gsr": float(np.mean(grasps)) if grasps else None,
        "psr": float(np.mean(places)) if places else None,
        "pos": float(np.mean(pos)) if pos else None,
        "rot": float(np.mean(rot)) if rot else None,
        "tsr": float(np.mean([r["success"] for r in runs])) if runs else None,
    }


def exp4(results: dict, tasks: list[str]) -> str:
    out = [
        "| task | own layout | new layouts: TSR = PTR | PTR / own TSR | time per run (s) | failed nodes (new "
        "layouts) |",
        "|---|---|---|---|---|---|",
    ]
    new_all = []
    for t in tasks:
        e = results["executions"].get(t)
        if not e:
            continue
        new_runs = [r for r in e["runs"][1:]]
        new_all += new_runs
        own = "success" if e["own"]["tsr"] == 1.0 else "failed: " + _why(e["own"]["failures"])
        out.append(
            f"| `{t}` | {own} | {_f(e['new'].get('tsr'), 2)} ({len(new_runs)}) | {_f(e['ptr_ratio'], 2)} | "
            f"{_f(e['new'].get('time_s'), 0)} | {_why(e['new'].get('failures', [])) or '-'} |"
        )
    tsr = float(np.mean([r["success"] for r in new_all])) if new_all else None
    out.append(f"| **letters + towers** | | **{_f(tsr, 3)}** ({len(new_all)}) | | | |")
    out.append(f"| paper (Exp IV) | | {PAPER['tsr_exp4']} | | | |")
    return "\n".join(out)


def _why(failures: list[dict]) -> str:
    return "; ".join(
        f"seed {f['seed']}: "
        + (f"step {f['step']} {f['node']} {f['object']} ({f['arm']}): " if "step" in f else "")
        + f["reason"]
        for f in failures
    )


ABLATIONS = {
    "full": "full (relative placements, verify + retry once, cross-hand arms)",
    "no_verify": "no CoT verification (no verify conditions, no retries)",
    "no_graph": "no graph (object-list order, recorded table poses, no relations)",
    "absolute_only": "no relative placements (absolute poses only)",
    "plan_arms": "demonstrator's arms instead of the cross-hand rule",
}


def ablations(results: dict, groups: dict[str, list[str]]) -> str:
    heads = list(groups)
    out = [
        "| variant | " + " | ".join(f"TSR {h} (new layouts)" for h in heads) + " | cross-hand reward |",
        "|---|" + "---|" * len(heads) + "---|",
    ]
    for key, label in ABLATIONS.items():
        cells, rewards = [], []
        for h in heads:
            runs_tsr = []
            for t in groups[h]:
                e = results["executions"].get(t)
                if not e:
                    continue
                s = e["new"] if key == "full" else (e.get("ablations") or {}).get(key)
                if s and s.get("runs"):
                    runs_tsr.append((s["tsr"], s["runs"]))
                    if s.get("cross_hand_reward") is not None:
                        rewards.append(s["cross_hand_reward"])
            n = sum(r for _, r in runs_tsr)
            cells.append(f"{_f(sum(t * r for t, r in runs_tsr) / n)} ({n})" if n else "-")
        out.append(
            f"| {label} | "
            + " | ".join(cells)
            + f" | {_f(float(np.mean(rewards)) if rewards else None, 2)} |"
        )
    lit = results.get("literal")
    if lit:
        cells = []
        for h in heads:
            ss = [lit["executions"][t] for t in groups[h] if t in lit["executions"]]
            n = sum(s["runs"] for s in ss)
            cells.append(f"{_f(sum(s['tsr'] * s['runs'] for s in ss) / n)} ({n})" if n else "-")
        sc = lit["scores"]
        out.append(
            "| literal engine rules (`recipes/engine_paper_literal.yaml`) | " + " | ".join(cells) + " | |"
        )
        out.append(
            f"\nLiteral engine rules, Exp I: GRA {_f(_mean(sc, 'gra'))} (frame-exact "
            f"{_f(_mean(sc, 'gra_exact'))}), "
            f"TSA {_f(_mean(sc, 'tsa'))}, PC {_f(_mean(sc, 'pc'))}, OA {_f(_mean(sc, 'oa'))} over {len(sc)} "
            "episodes."
        )
    return "\n".join(out)


def _policy_sections(results: dict) -> list[str]:
    if not results.get("policy_plans"):
        return []
    from gfvla_reproduce.policy_tables import exp2_policy

    return [
        "## Exp II: plans generated by the GF-VLA policy's LLM head and its ablation switches",
        exp2_policy(results),
    ]


def report(results: dict) -> str:
    s = results["study"]
    exp3_tasks = [t for t in s["tasks"] if _family(t) not in ("letters", "towers")]
    exp4_tasks = [t for t in s["tasks"] if _family(t) in ("letters", "towers")]
    tm = results["timings"]
    return (
        "\n\n".join(
            [
                f"# gfvla reproduce ({s['name']})",
                conditions(results),
                "## Exp I: graph and segmentation accuracy (converted demos against the recordings' ground "
                "truth)",
                exp1(results),
                "## Exp II: planning (rule planner's plans against the ground-truth plans; VC from the "
                "executions)",
                exp2(results),
                *_policy_sections(results),
                "## Exp III: grasp and place (each task's demo plan, own + new layouts)",
                exp3(results, exp3_tasks),
                "## Exp IV: long-horizon assemblies from one demo each",
                exp4(results, exp4_tasks),
                "## Ablations (executions in new layouts)",
                ablations(results, {"Exp III": exp3_tasks, "Exp IV": exp4_tasks}),
                f"Time: record {tm.get('record_s')} s, convert {tm.get('convert_s')} s, "
                f"score {tm.get('score_s')} s, execute {tm.get('execute_s')} s"
                + (f", literal {tm['literal_s']} s" if "literal_s" in tm else "")
                + (f", GF-VLA plans {tm['policy_s']} s" if "policy_s" in tm else "")
                + f"; total {tm.get('total_s')} s.",
            ]
        )
        + "\n"
    )
