"""A gfvla error that ends one of LeRobot's commands prints as its one line; other exceptions keep the traceback."""

from __future__ import annotations

import subprocess
import sys

PROGRAM = """
import sys
import lerobot_policy_gfvla
from lerobot_policy_gfvla.errors import GfvlaPolicyError
if sys.argv[1] == "ours":
    raise GfvlaPolicyError("a plan is 403 bytes, over --policy.max_plan_len=384; pass --policy.max_plan_len=403")
raise KeyError("not ours")
"""


def run(kind: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PROGRAM, kind], capture_output=True, text=True, timeout=300)


def test_a_plugin_error_reaching_the_top_is_one_line_and_exit_1():
    ours = run("ours")
    assert ours.returncode == 1
    last = ours.stderr.strip().splitlines()
    assert (
        last[-1]
        == "-c: error: a plan is 403 bytes, over --policy.max_plan_len=384; pass --policy.max_plan_len=403"
    )
    assert "Traceback" not in ours.stderr
    other = run("other")
    assert other.returncode == 1 and "Traceback" in other.stderr and "KeyError: 'not ours'" in other.stderr
