"""Run the benchmark scripts in this folder one after another, report which missed its target, and refresh the
results table of docs/benchmarks.md (`make bench`).

Each script prints its own report and records its headline figures through `_report.record`; this runner
collects them and rewrites two marked blocks of docs/benchmarks.md: the machine it ran on, and one row per
figure (the rows of scripts not run this time are kept if the same machine, with the same library versions,
made them; otherwise the table starts afresh, so that it always describes one machine). `--only analyze
viewer` runs `bench_analyze.py` and `bench_viewer.py` alone; `--no-table` leaves docs/benchmarks.md as it is.

    .venv/bin/python benchmarks/run_all.py [--only NAME ...] [--no-table]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path

here = Path(__file__).parent
DOC = here.parent / "docs" / "benchmarks.md"
MACHINE = ("<!-- machine:begin (written by benchmarks/run_all.py) -->", "<!-- machine:end -->")
TABLE = (
    "<!-- results:begin (written by benchmarks/run_all.py; `make bench` refreshes it) -->",
    "<!-- results:end -->",
)


def machine() -> str:
    """The machine in one paragraph: CPU, cores, memory, system and the versions that decide the figures."""
    cpu = (
        next(
            (
                ln.split(":", 1)[1].strip()
                for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")
            ),
            platform.processor() or "unknown CPU",
        )
        if Path("/proc/cpuinfo").exists()
        else (platform.processor() or "unknown CPU")
    )
    mem = ""
    if Path("/proc/meminfo").exists():
        kb = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
        mem = f", {kb / 1024**2:.0f} GiB of memory"

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "absent"

    libs = ", ".join(f"{d} {version(d)}" for d in ("lerobot", "torch", "numpy", "mujoco", "rerun-sdk"))
    return (
        f"**Machine**: {cpu}, {os.cpu_count()} logical CPUs{mem}; {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}; {libs}."
    )


def table(rows: list[dict]) -> str:
    cell = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    met = {True: "met", False: "**missed**", None: ""}
    out = ["| benchmark | measure | result | target | met |", "|---|---|---|---|---|"]
    out += [
        f"| `{r['bench']}` | {cell(r['measure'])} | {cell(r['value'])} | {cell(r['target'])} | "
        f"{met[r['met']]} |"
        for r in rows
    ]
    return "\n".join(out)


def old_rows(text: str) -> list[dict]:
    """The rows of the table as docs/benchmarks.md holds it now."""
    if TABLE[0] not in text:
        return []
    block = text.split(TABLE[0], 1)[1].split(TABLE[1], 1)[0]
    rows = []
    for ln in block.strip().splitlines()[2:]:
        cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln.strip())[1:-1]]
        if len(cells) == 5:
            met = {"met": True, "**missed**": False}.get(cells[4])
            rows.append(
                {
                    "bench": cells[0].strip("`"),
                    "measure": cells[1],
                    "value": cells[2],
                    "target": cells[3],
                    "met": met,
                }
            )
    return rows


def replace_block(text: str, marks: tuple[str, str], body: str) -> str:
    if marks[0] in text and marks[1] in text:
        head, rest = text.split(marks[0], 1)
        return f"{head}{marks[0]}\n{body}\n{marks[1]}{rest.split(marks[1], 1)[1]}"
    return f"{text.rstrip()}\n\n{marks[0]}\n{body}\n{marks[1]}\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--only", nargs="+", metavar="NAME", help="run bench_NAME.py only (several names allowed)"
    )
    ap.add_argument("--no-table", action="store_true", help="do not rewrite docs/benchmarks.md")
    args = ap.parse_args()
    scripts = sorted(here.glob("bench_*.py"))
    if args.only:
        wanted = {n.removeprefix("bench_").removesuffix(".py") for n in args.only}
        unknown = wanted - {s.stem.removeprefix("bench_") for s in scripts}
        if unknown:
            raise SystemExit(
                f"no benchmark named {', '.join(sorted(unknown))}; the scripts are "
                f"{', '.join(s.stem.removeprefix('bench_') for s in scripts)}"
            )
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in wanted]
    failed, new = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for script in scripts:
            print(f"\n=== {script.name} ===", flush=True)
            results = Path(tmp) / f"{script.stem}.jsonl"
            env = {**os.environ, "GFVLA_BENCH_RESULTS": str(results)}
            code = subprocess.run([sys.executable, str(script)], env=env).returncode
            if code != 0:
                failed.append(script.name)
            rows = [json.loads(ln) for ln in results.read_text().splitlines()] if results.exists() else []
            if not rows:
                rows = [
                    {
                        "bench": script.name,
                        "measure": "(no figure recorded)",
                        "value": f"exit status {code}",
                        "target": "",
                        "met": False,
                    }
                ]
            new += rows
    print("\nbenchmarks that missed a target:", ", ".join(failed) if failed else "none")
    if not args.no_table:
        text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
        ran, here_now = {s.name for s in scripts}, machine()
        same_machine = (
            MACHINE[0] in text and text.split(MACHINE[0], 1)[1].split(MACHINE[1], 1)[0].strip() == here_now
        )
        kept = [r for r in old_rows(text) if r["bench"] not in ran] if same_machine else []
        if not same_machine and old_rows(text):
            print(
                "another machine (or other library versions) made the table: its rows are dropped, not mixed"
            )
        rows = sorted(kept + new, key=lambda r: r["bench"])  # stable: each script's rows in their own order
        text = replace_block(replace_block(text, MACHINE, here_now), TABLE, table(rows))
        DOC.write_text(text)
        print(f"refreshed {DOC.relative_to(here.parent)}: {len(new)} row(s) from this run, {len(kept)} kept")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
