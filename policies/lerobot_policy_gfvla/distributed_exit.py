"""A clean exit for multi-process CPU training (`accelerate launch --multi_gpu ... lerobot-train`, gloo).

Seen with torch 2.11 on a busy machine, now and then: after "End of training" one rank never exits. Its
main thread, holding the GIL, frees the DDP-wrapped policy; the DDP reducer holds the last reference to the gloo
process group, whose destructor joins gloo's worker thread; that thread is still destroying the last barrier's work
object, whose tensors need the GIL to drop their Python objects. Neither moves, and the launcher waits for ever.

The race needs the process group to be destroyed right after the last collective. Holding one more reference until
the interpreter exits (an `atexit` hook, which runs after `lerobot-train` has returned) moves that destruction to a
moment when gloo's threads are long idle. Nothing else changes: the group is still shut down by
`destroy_process_group()`, and only its memory is kept a little longer."""

from __future__ import annotations

import atexit

_held: list = []


def hold_process_group_until_exit() -> bool:
    """Keep the default process group alive until exit if it is a gloo group; True if one is held (once per
    process: later calls, and processes without torch.distributed, do nothing)."""
    import torch.distributed as dist

    if _held or not (dist.is_available() and dist.is_initialized()) or dist.get_backend() != "gloo":
        return False
    _held.append(dist.group.WORLD)
    atexit.register(_held.clear)
    return True
