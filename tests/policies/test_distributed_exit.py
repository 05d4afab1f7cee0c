"""GF-VLA holds the gloo process group its DDP wrapper uses until the process exits
(lerobot_policy_gfvla.distributed_exit): nothing without a group, the very group DDP uses, once, kept past
`destroy_process_group()` and the wrapper, and let go by the exit hook. Checked in a fresh process with a one-rank gloo
group, so that the hook is this process's own.

That this ends the exit hang is shown by running the two-process training tests under load, not here: the race
needs two ranks and a starved gloo thread."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

PROBE = textwrap.dedent(
    """
    import atexit, gc, socket
    import torch, torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel as DDP
    from lerobot_policy_gfvla import distributed_exit
    from policy_helpers import tiny_policy

    assert not distributed_exit.hold_process_group_until_exit(), "held without a process group"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=0, world_size=1)
    policy = tiny_policy()  # the policy holds the group from its constructor on
    assert len(distributed_exit._held) == 1
    assert not distributed_exit.hold_process_group_until_exit(), "held twice"
    ddp = DDP(policy)
    assert ddp.process_group is distributed_exit._held[0], "not the group DDP uses"
    dist.barrier()
    dist.destroy_process_group()
    del ddp, policy
    gc.collect()
    assert len(distributed_exit._held) == 1, "let go before exit"
    atexit._run_exitfuncs()
    assert distributed_exit._held == [], "the exit hook did not let the group go"
    print("ok")
    """
)


def test_the_gloo_group_outlives_ddp_and_is_released_at_exit(tmp_path):
    r = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).parent), "OMP_NUM_THREADS": "1"},
    )
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
