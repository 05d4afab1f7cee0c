"""Reading small YAML / JSON documents (configs, recipes, metadata) with one-line errors naming the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gfvla_data.errors import GfvlaError


def read_document(
    path: str | Path, kind: str = "yaml", error: type[GfvlaError] = GfvlaError, label: str | None = None
) -> Any:
    """Parse `path` as `kind` ("yaml", "json", or "auto" = JSON for a .json suffix, else YAML). A syntax error
    raises `error` with one line: the file, "not valid <label>", the line where known, and "fix the syntax"."""
    path = Path(path)
    if kind == "auto":
        kind = "json" if path.suffix.lower() == ".json" else "yaml"
    label = label or kind.upper()
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror}); pass an existing {label} file") from None
    if kind == "json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise error(
                f"{path}: not valid {label} at line {exc.lineno} ({exc.msg}); fix the syntax"
            ) from None
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise error(
            f"{path}: not valid {label}{at} ({getattr(exc, 'problem', None) or str(exc).splitlines()[0]}); "
            "fix the syntax"
        ) from None
