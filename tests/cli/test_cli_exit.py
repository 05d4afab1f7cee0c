"""The `gfvla` command ends quickly: `console_main` runs `main()` and then takes every object alive out of the
collector's passes at interpreter exit (`gc.freeze`); `main()` called from Python leaves the collector alone."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def run(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True, timeout=120
    )


def test_console_main_returns_the_commands_code_and_freezes_the_collector(tmp_path):
    out = tmp_path / "demo.parquet"
    r = run(
        """
        import gc, sys
        before = gc.get_freeze_count()  # what the interpreter froze at its start
        from gfvla_cli import main as m
        sys.argv = ["gfvla", "tracks", "synth", "pick_place", "--out", sys.argv[1]]
        rc = m.console_main()
        print(rc, gc.get_freeze_count() > before + 10_000)
        sys.exit(rc)
    """,
        str(out),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[-2:] == ["0", "True"] and out.is_file()


def test_a_user_error_keeps_its_exit_code_through_console_main(tmp_path):
    r = run(
        """
        import sys
        from gfvla_cli import main as m
        sys.argv = ["gfvla", "tracks", "check", sys.argv[1]]
        sys.exit(m.console_main())
    """,
        str(tmp_path / "missing.parquet"),
    )
    assert r.returncode == 2 and "missing.parquet" in r.stderr.strip().splitlines()[-1]


def test_main_called_from_python_leaves_the_collector_alone(tmp_path):
    r = run(
        """
        import gc, sys
        before = gc.get_freeze_count()
        from gfvla_cli.main import main
        rc = main(["tracks", "synth", "pick_place", "--out", sys.argv[1]])
        print(rc, gc.get_freeze_count() == before)
    """,
        str(tmp_path / "demo.parquet"),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[-2:] == ["0", "True"]


def test_the_installed_command_is_console_main():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "gfvla"]
    assert ep.value == "gfvla_cli.main:console_main"
