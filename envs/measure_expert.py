"""Measure the expert over N seeds for every task (and a few variations); writes one JSON line per task.
Usage: python envs/measure_expert.py N OUT.jsonl [task ...]"""

import sys

from lerobot_env_gfvla.evaluate import as_json_line, eval_expert
from lerobot_env_gfvla.tasks import TASKS

n, out = int(sys.argv[1]), sys.argv[2]
tasks = sys.argv[3:] or list(TASKS)
with open(out, "a") as f:
    for t in tasks:
        r = eval_expert(t, n, progress=False)
        f.write(as_json_line(r) + "\n")
        f.flush()
        print(as_json_line(r), flush=True)
