"""JSON files that appear whole or not at all (a run killed mid-write leaves the previous version)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def atomic_write_json(path: Path, data: Any, sync: bool = True) -> None:
    """Write `data` to a temporary file beside `path`, then rename it over `path`; `sync` flushes it to disk
    first (off for files that only feed progress bars)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, default=str)
        if sync:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)
