"""The Exp II table of the GF-VLA policy's generated plans: a row per planner (the rule planner, GF-VLA and
each of its ablation switches), strict figures (a plan that does not parse scores 0) beside lenient ones
(parsed plans only), with the training conditions stated."""

from __future__ import annotations

import numpy as np

from gfvla_reproduce.cells import number as _f

LABELS = {
    "gfvla": "GF-VLA (graph, CoT plan, two heads)",
    "no_graph": "GF-VLA, no graph (`use_graph=false`)",
    "no_cot": "GF-VLA, no CoT (`use_cot=false`)",
    "single_head": "GF-VLA, single head (`dual_head=false`)",
}


def _vc(runs: list[dict]) -> tuple[float | None, int]:
    checks = [tuple(v) for r in runs for v in r.get("verifications", [])]
    return (float(np.mean([a == b for a, b in checks])) if checks else None), len(checks)


def _rule_row(results: dict, pp: dict) -> str:
    rows = results["scores"]
    layouts = 1 + results["study"]["ablation_layouts"]
    runs = [r for e in results["executions"].values() for r in e["runs"][:layouts]]
    vc, n = _vc(runs)
    tsr = float(np.mean([r["success"] for r in runs])) if runs else None
    pc = float(np.mean([r["pc"] for r in rows if r["pc"] is not None])) if rows else None
    oa = float(np.mean([r["oa"] for r in rows if r["oa"] is not None])) if rows else None
    return (
        f"| rule planner (no LLM) | {len(rows)} (all) | {len(rows)} / {len(rows)} | {_f(pc)} | {_f(pc)} | "
        f"{_f(oa)} | {_f(oa)} | {_f(vc)} ({n}) | {_f(tsr)} ({len(runs)}) | - |"
    )


def _executions(entry: dict) -> tuple[str, str]:
    runs = succ = 0
    details = []
    for e in entry["executions"].values():
        runs += e["runs"]
        succ += round(e["tsr"] * e["runs"])
        details += e.get("run_details", [])
    vc, n = _vc(details)
    return f"{_f(vc)} ({n})", (f"{_f(succ / runs)} ({runs})" if runs else "-")


def exp2_policy(results: dict) -> str:
    pp = results["policy_plans"]
    t = pp["training"]
    s = results["study"]
    held = pp["held_out_episodes"]
    head = (
        "| planner | episodes | plans that parse | PC strict | PC parsed | OA strict | OA parsed | VC "
        "(checks) | "
        f"TSR own + {s['ablation_layouts']} new layout(s) (runs) | loss plan / action (first -> last) |"
    )
    out = [head, "|---|---|---|---|---|---|---|---|---|---|", _rule_row(results, pp)]
    for variant, entry in pp["variants"].items():
        losses = " / ".join(
            "-" if v is None else f"{v[0]:.2f} -> {v[1]:.2f}"
            for v in (entry["plan_loss"], entry["action_loss"])
        )
        if entry["plans"] is None:
            out.append(
                f"| {LABELS[variant]} | - | no plan head: nothing generated | - | - | - | - | - | - | "
                f"{losses} |"
            )
            continue
        vc, tsr = _executions(entry)
        for split, sc in entry["scores"].items():
            out.append(
                f"| {LABELS[variant]} | {sc['episodes']} ({split}) | {sc['parsed']} / {sc['episodes']} | "
                f"{_f(sc['pc_strict'])} | {_f(sc['pc_parsed'])} | {_f(sc['oa_strict'])} | "
                f"{_f(sc['oa_parsed'])} | {vc if split == 'train' else '-'} | "
                f"{tsr if split == 'train' else '-'} | {losses} |"
            )
    errors = [
        f"`{v}` episode {p['episode']} ({p['task']}): {p['error'][:120]}"
        for v, e in pp["variants"].items()
        for p in (e["plans"] or [])
        if p["error"]
    ]
    unbuildable = [
        f"`{v}` {task}: {x['not_executable'][:160]}"
        for v, e in pp["variants"].items()
        for task, x in (e.get("executions") or {}).items()
        if x.get("not_executable")
    ]
    cfg = (
        f"hidden {t['hidden_size']}, {t['num_hidden_layers']} layers, {t['num_attention_heads']} heads, "
        f"MLP {t['intermediate_size']}, "
        + ", ".join(f"{k} {v}" for k, v in t["extra"].items())
        + f", max_plan_len {pp['max_plan_len']} bytes"
    )
    split = (
        f"trained on episodes {pp['train_episodes']}, episodes {held} held out (each task's last demo)"
        if held
        else "one demo per task, so the policy is evaluated on the episodes it trained on (no held-out demos)"
    )
    notes = [
        f"Conditions: `lerobot-train` {t['steps']} steps per variant ({_schedule(t)}), batch "
        f"{t['batch_size']}, lr {t['lr']}, seed {t['seed']}, in-code LLaMA ({cfg}), the demos' "
        f"camera images, state and scene graph at {pp['dataset_fps']} fps (action stride "
        f"{max(1, round(pp['dataset_fps'] / 5))}); {split}. Plans are generated greedily "
        "from each episode's first frame. Strict: a plan that does not parse scores 0 and its executions "
        "fail; "
        "parsed: the mean over the plans that parse. Executions: each task's first demo's generated plan in "
        "the "
        "rule planner's layouts (its own and the first new ones); VC from those executions.",
    ]
    if errors:
        shown = errors[:8]
        notes.append(
            "Parse failures: "
            + "; ".join(shown)
            + (f"; and {len(errors) - len(shown)} more (results.json)" if len(errors) > len(shown) else "")
            + "."
        )
    if unbuildable:
        notes.append(
            "Plans that parse but cannot run in the scene (counted as failed runs): "
            + "; ".join(unbuildable)
            + "."
        )
    return "\n".join(out) + "\n\n" + "\n\n".join(notes)


def _schedule(training: dict) -> str:
    if training.get("head_schedule", "alternate") == "joint":
        return "joint heads: both heads on every step"
    return f"alternating heads: {training['steps'] // 2} plan-head steps"
