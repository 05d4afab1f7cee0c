"""What a dataset check reports: findings (file, message, severity), at most a few of one kind per file."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from gfvla_conversion.common.errors import exception_line

MAX_FINDINGS_PER_CHECK = 5  # a broken column reports its first few rows, not every frame


@dataclass(frozen=True)
class Finding:
    path: str  # relative to the dataset root
    message: str
    severity: str = "error"  # "error" | "warning"

    def __str__(self) -> str:
        return f"{self.severity}: {self.path}: {self.message}"


class FindingLog:
    """The findings of one validation, in the order found."""

    def __init__(self) -> None:
        self.findings: list[Finding] = []
        self._counts: dict[tuple[str, str], int] = defaultdict(int)

    def error(self, path: str, message: str, key: str | None = None) -> None:
        self._add(Finding(path, message, "error"), key)

    def warning(self, path: str, message: str, key: str | None = None) -> None:
        self._add(Finding(path, message, "warning"), key)

    def _add(self, f: Finding, key: str | None) -> None:
        if key is not None:
            self._counts[(f.path, key)] += 1
            n = self._counts[(f.path, key)]
            if n > MAX_FINDINGS_PER_CHECK:
                return
            if n == MAX_FINDINGS_PER_CHECK:
                f = Finding(
                    f.path, f.message + " (further findings of this kind in this file not shown)", f.severity
                )
        self.findings.append(f)


def rel_path(root: Path, p: Path) -> str:
    try:
        return p.relative_to(root).as_posix()
    except ValueError:
        return str(p)


def short_error(exc: Exception) -> str:
    return exception_line(exc)[:200]
