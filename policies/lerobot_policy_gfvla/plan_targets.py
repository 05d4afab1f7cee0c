"""The plan head's text: training targets read from a gfvla dataset, and the parsing of what the head generates.

The target is the episode's behaviour-tree plan as gfvla.plan/1 JSON (the `gf.plan` column, repeated on every frame
of an episode so that LeRobot's edit tools keep it). The `plan` language row holds the same plan as readable lines,
which cannot be parsed back into a `Plan`; the JSON can, so a generated plan is checked with `json.loads` and
`Plan.from_dict` and every failure is counted.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan
from lerobot_policy_gfvla.compact_plan import to_compact, to_plan_dict
from lerobot_policy_gfvla.errors import GfvlaPolicyError

PLAN_COLUMN = "gf.plan"
log = logging.getLogger(__name__)


def plan_target_text(plan: dict, fields: str, where: str = "plan") -> str:
    """The plan head's text for a gfvla.plan/1 dict. `compact` is the decisions in the compact form
    (`compact_plan`); `core` the same decisions as compact JSON with each step's `reason` and `verify` empty;
    `full` every field as the dataset wrote it."""
    parsed = Plan.from_dict(plan, where=where)  # refuses what is not a plan
    if fields == "compact":
        return to_compact(plan)
    if fields == "full":
        return json.dumps(plan, separators=(",", ":"))
    core = {
        "schema": plan["schema"],
        "steps": [{"node": s.node, "param": s.param, "reason": "", "verify": ""} for s in parsed.steps],
    }
    return json.dumps(core, separators=(",", ":"))


def read_episode_plans(root: Path, fields: str) -> dict[int, str]:
    """episode_index -> plan target text, from the `gf.plan` column of `root/data/*/*.parquet` (first frame)."""
    files = sorted(Path(root).glob("data/*/*.parquet"))
    if not files:
        raise GfvlaPolicyError(
            f"{root}: no data/*/*.parquet files; pass the dataset's folder as --dataset.root"
        )
    plans: dict[int, str] = {}
    for f in files:
        if PLAN_COLUMN not in pq.read_schema(f).names:
            raise GfvlaPolicyError(
                f"{f}: no {PLAN_COLUMN} column, so there is no plan to train the plan head on; "
                "convert the recordings with gfvla, or pass --policy.use_cot=false"
            )
        table = pq.read_table(f, columns=["episode_index", PLAN_COLUMN])
        for ep, text in zip(table.column("episode_index").to_pylist(), table.column(PLAN_COLUMN).to_pylist()):
            if ep in plans or not text:
                continue
            where = f"{f.name} episode {ep} {PLAN_COLUMN}"
            try:
                plans[ep] = plan_target_text(json.loads(text), fields, where)
            except (json.JSONDecodeError, GfvlaError, KeyError, TypeError, AttributeError) as exc:
                raise GfvlaPolicyError(
                    f"{where} is not a gfvla.plan/1 plan ({exc}); reconvert the dataset, or "
                    "pass --policy.use_cot=false"
                ) from None
    return plans


def check_plan_lengths(plans: dict[int, str], max_plan_len: int) -> None:
    """Refuse, before any training step, a dataset whose plan targets do not fit the plan head's `max_plan_len`
    bytes: the head could neither learn nor write their ends."""
    sizes = {ep: len(text.encode("utf-8")) for ep, text in plans.items()}
    over = sorted(ep for ep, n in sizes.items() if n > max_plan_len)
    if over:
        worst = max(over, key=sizes.__getitem__)
        raise GfvlaPolicyError(
            f"{len(over)} of the dataset's {len(plans)} plans are over --policy.max_plan_len={max_plan_len} bytes "
            f"(episodes {over[:5]}; the longest, episode {worst}, is {sizes[worst]}); pass "
            f"--policy.max_plan_len={sizes[worst]} or more, or drop those episodes with --dataset.episodes"
        )


def parse_plan(text: str) -> tuple[Plan | None, str | None]:
    """(plan, None) when `text` is a gfvla.plan/1 plan, as JSON or in the compact form (which never starts with
    `{`), else (None, why)."""
    try:
        if not text.lstrip().startswith("{"):
            return Plan.from_dict(to_plan_dict(text, where="generated plan"), where="generated plan"), None
        return Plan.from_dict(json.loads(text), where="generated plan"), None
    except json.JSONDecodeError as exc:
        return None, f"not JSON ({exc.msg} at byte {exc.pos})"
    except GfvlaError as exc:
        return None, str(exc)
    except (AttributeError, TypeError, KeyError) as exc:
        return None, f"not a plan object ({type(exc).__name__}: {exc})"


@dataclass
class PlanParseStats:
    """Generated plans since the policy was built: how many, and how many failed to parse."""

    generated: int = 0
    parse_failures: int = 0
    last_error: str | None = None

    def record(self, text: str) -> Plan | None:
        plan, err = parse_plan(text)
        self.generated += 1
        if err is not None:
            self.parse_failures += 1
            self.last_error = err
            log.warning(
                "GF-VLA: a generated plan does not parse (%s); %d of %d generated plans failed so far",
                err,
                self.parse_failures,
                self.generated,
            )
        return plan

    def to_dict(self) -> dict:
        return {
            "generated": self.generated,
            "parse_failures": self.parse_failures,
            "parse_failure_rate": self.parse_failures / self.generated if self.generated else None,
            "last_error": self.last_error,
        }
