"""The one room that changes LeRobot's behaviour (`gfvla_conversion.lerobot_changes`).

- Nothing outside it assigns an attribute of a LeRobot, PIL, torchvision or transformers module or edits
  `sys.modules` for them (an AST scan of every Python file of the project: code, tests, benchmarks, scripts).
- Its changes exist only while a conversion runs: absent before, absent after `convert()` returns (also when it
  fails), and never made in a process that uses gfvla as a library (its writer included) without converting.
- Under a LeRobot version it was not tested with it changes nothing and says so in one warning line.
- A real `LeRobotDataset` whose streaming encoder lacks an attribute the no-drop wait reads: the conversion stops
  with one line naming it, and no frame is silently dropped.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fixtures import bagmaker as bm
from fixtures.datasets import CONFIG, analyze, make_episode, spec

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "conversion" / "gfvla_conversion" / "lerobot_changes"
WATCHED = ("lerobot", "PIL", "torchvision", "transformers")
SKIPPED_FOLDERS = {".venv", ".git", "__pycache__", "node_modules", "build", "dist"}
TOPIC_MAP = ROOT / "recipes" / "gfvla_sim_trials.yaml"

pytestmark = pytest.mark.timeout(400)


# --- (a) nothing outside the room changes them
# ------------------------------------------------------------------------------------------------------------


def _watched(module: str) -> bool:
    return module.split(".")[0] in WATCHED


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError, AttributeError):
        return False


class _ChangeFinder(ast.NodeVisitor):
    """Statements that change a watched module: `m.x = ...`, `del m.x`, `setattr(m, ...)` (also monkeypatch's
    and `mock.patch.object`'s), `monkeypatch.setattr("lerobot....", ...)`, and edits of `sys.modules` for a
    watched name (item assignment, del, pop/update/setdefault, monkeypatch's setitem/delitem, `mock.patch.dict`)."""

    def __init__(self) -> None:
        self.modules: dict[str, str] = {}  # local name -> the watched module it is bound to
        self.found: list[tuple[int, str]] = []

    # names bound to modules
    def visit_Import(self, node: ast.Import) -> None:
        for a in node.names:
            if _watched(a.name):
                if a.asname:
                    self.modules[a.asname] = a.name
                else:
                    self.modules[a.name.split(".")[0]] = a.name.split(".")[0]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level == 0 and node.module and _watched(node.module):
            for a in node.names:
                if _is_module(f"{node.module}.{a.name}"):
                    self.modules[a.asname or a.name] = f"{node.module}.{a.name}"

    def _module_of(self, expr: ast.expr) -> str | None:
        """The watched module an expression names (`vu`, `lerobot.datasets.video_utils`), else None."""
        if isinstance(expr, ast.Name):
            return self.modules.get(expr.id)
        if isinstance(expr, ast.Attribute):
            base = self._module_of(expr.value)
            if base is not None and _is_module(f"{base}.{expr.attr}"):
                return f"{base}.{expr.attr}"
        return None

    def _sys_modules(self, expr: ast.expr) -> bool:
        return (
            isinstance(expr, ast.Attribute)
            and expr.attr == "modules"
            and isinstance(expr.value, ast.Name)
            and expr.value.id == "sys"
        )

    def _watched_key(self, key: ast.expr | None) -> bool:
        # a key that is not a constant string may be anything: counted as a change
        return not (isinstance(key, ast.Constant) and isinstance(key.value, str)) or _watched(key.value)

    def _target(self, t: ast.expr, line: int) -> None:
        if isinstance(t, ast.Attribute) and (m := self._module_of(t.value)):
            self.found.append((line, f"assigns {m}.{t.attr}"))
        elif isinstance(t, ast.Subscript) and self._sys_modules(t.value) and self._watched_key(t.slice):
            self.found.append((line, "edits sys.modules"))
        elif isinstance(t, (ast.Tuple, ast.List)):
            for e in t.elts:
                self._target(e, line)

    def visit_Assign(self, node: ast.Assign) -> None:
        for t in node.targets:
            self._target(t, node.lineno)
        self.generic_visit(node)

    def visit_AugAssign(self, node: ast.AugAssign) -> None:
        self._target(node.target, node.lineno)
        self.generic_visit(node)

    def visit_AnnAssign(self, node: ast.AnnAssign) -> None:
        self._target(node.target, node.lineno)
        self.generic_visit(node)

    def visit_Delete(self, node: ast.Delete) -> None:
        for t in node.targets:
            self._target(t, node.lineno)
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        f, args = node.func, node.args
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
        if name in ("setattr", "delattr", "object") and args:
            if m := self._module_of(args[0]):
                self.found.append((node.lineno, f"{name}({m}, ...)"))
            elif (
                isinstance(args[0], ast.Constant)
                and isinstance(args[0].value, str)
                and _watched(args[0].value)
            ):
                self.found.append((node.lineno, f"{name}({args[0].value!r}, ...)"))
        if (
            name in ("setitem", "delitem", "dict")
            and args
            and self._sys_modules(args[0])
            and self._watched_key(args[1] if len(args) > 1 else None)
        ):
            self.found.append((node.lineno, f"{name}(sys.modules, ...)"))
        if (
            isinstance(f, ast.Attribute)
            and self._sys_modules(f.value)
            and f.attr in ("pop", "update", "setdefault", "clear", "popitem", "__setitem__", "__delitem__")
            and self._watched_key(args[0] if args and f.attr != "update" else None)
        ):
            self.found.append((node.lineno, f"sys.modules.{f.attr}(...)"))
        self.generic_visit(node)


def changes_in(path: Path) -> list[str]:
    finder = _ChangeFinder()
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):  # every import first, wherever it is: a name may be used above its import
        if isinstance(node, ast.Import):
            finder.visit_Import(node)
        elif isinstance(node, ast.ImportFrom):
            finder.visit_ImportFrom(node)
    finder.visit(tree)
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    return [f"{shown}:{line}: {what}" for line, what in sorted(finder.found)]


def project_files() -> list[Path]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if SKIPPED_FOLDERS & set(rel.parts) or path.is_relative_to(ROOM):
            continue
        out.append(path)
    return out


def test_nothing_outside_the_room_changes_lerobot_pil_torchvision_or_transformers():
    files = project_files()
    assert len(files) > 100 and Path(__file__) in files
    assert [c for f in files for c in changes_in(f)] == []


def test_the_scan_sees_every_kind_of_change(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        textwrap.dedent("""\
        import sys
        import PIL.Image
        import lerobot.datasets.video_utils as vu
        from lerobot.datasets import compute_stats
        from lerobot.datasets import LeRobotDataset
        from unittest import mock

        def f(monkeypatch):
            compute_stats.RunningQuantileStats = object
            vu.Image = None
            PIL.Image.open = None
            setattr(compute_stats, "x", 1)
            monkeypatch.setattr(vu, "quantize_depth", None)
            monkeypatch.setattr("lerobot.datasets.dataset_writer.embed_images", None)
            sys.modules["transformers"] = None
            del sys.modules["torchvision"]
            sys.modules.pop("lerobot.transforms", None)
            monkeypatch.setitem(sys.modules, "transformers", None)
            mock.patch.object(vu, "Image")
            LeRobotDataset.x = 1  # a class's attribute, not a module's: not counted
            sys.modules["gfvla_conversion.x"] = None  # not a watched module
        """)
    )
    found = changes_in(bad)
    assert [f.split(": ", 1)[1] for f in found] == [
        "assigns lerobot.datasets.compute_stats.RunningQuantileStats",
        "assigns lerobot.datasets.video_utils.Image",
        "assigns PIL.Image.open",
        "setattr(lerobot.datasets.compute_stats, ...)",
        "setattr(lerobot.datasets.video_utils, ...)",
        "setattr('lerobot.datasets.dataset_writer.embed_images', ...)",
        "edits sys.modules",
        "edits sys.modules",
        "sys.modules.pop(...)",
        "setitem(sys.modules, ...)",
        "object(lerobot.datasets.video_utils, ...)",
    ]


# --- (b) the changes exist only while a conversion runs
# ------------------------------------------------------------------------------------------------------------

# Run in a fresh interpreter: prints, as JSON, which of LeRobot's parts are not LeRobot's (or PIL's) own and
# which stand-ins `sys.modules` holds. Judged independently of the room's own bookkeeping: by where each
# object comes from.
PROBE = textwrap.dedent("""\
    import json, sys

    def not_own():
        out = []
        cs = sys.modules.get("lerobot.datasets.compute_stats")
        if cs is not None and not cs.RunningQuantileStats.__module__.startswith("lerobot."):
            out.append("RunningQuantileStats")
        vu = sys.modules.get("lerobot.datasets.video_utils")
        if vu is not None:
            if vu.Image is not sys.modules.get("PIL.Image"):
                out.append("video_utils.Image")
            if not vu.quantize_depth.__module__.startswith("lerobot."):
                out.append("quantize_depth")
        dw = sys.modules.get("lerobot.datasets.dataset_writer")
        if dw is not None and not dw.embed_images.__module__.startswith("lerobot."):
            out.append("embed_images")
        for name, m in list(sys.modules.items()):
            if type(m).__name__ == "_StandIn":
                out.append("stand-in " + name)
            if name.startswith("lerobot.") and m is not None:
                for k, v in list(vars(m).items()):
                    if type(v).__name__ == "_StandIn":
                        out.append(f"stood-in module {name}.{k}")
                    elif type(v).__name__ == "DeferredName" and (v._target is not None or v._module in sys.modules):
                        out.append(f"deferred {name}.{k}")  # its module is imported: it should be the real object
        return out

    def deferred_names_are_the_real_objects():
        # names left to import their module when first used give exactly the real object (imports it now)
        import importlib
        for name, m in list(sys.modules.items()):
            if name.startswith("lerobot.") and m is not None:
                for k, v in list(vars(m).items()):
                    if type(v).__name__ == "DeferredName":
                        if v._resolve() is not getattr(importlib.import_module(v._module), v._name):
                            return False
        return True
""")


def _probe(body: str) -> dict:
    code = PROBE + textwrap.dedent(body)
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=str(ROOT / "tests")
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_process_that_uses_gfvla_as_a_library_sees_lerobots_own_parts(tmp_path):
    got = _probe(f"""
        import importlib, pkgutil
        import gfvla_conversion
        for m in pkgutil.walk_packages(gfvla_conversion.__path__, "gfvla_conversion."):
            if not m.name.endswith(("mediapipe_hands", "sam2_masks")):
                importlib.import_module(m.name)
        from fixtures.datasets import CONFIG, analyze, make_episode, spec
        from gfvla_conversion.write.writer import EnrichedDatasetWriter
        seen = []
        with EnrichedDatasetWriter({str(tmp_path / "lib")!r}, spec(), engine_config=CONFIG) as w:
            ep = make_episode(0)
            w.add_episode(ep, analyze(ep.tracks))
            seen = not_own()
        import lerobot.datasets
        print(json.dumps({{"while_writing": seen, "after": not_own()}}))
    """)
    assert got == {"while_writing": [], "after": []}


def _bags(folder: Path, n: int = 1) -> Path:
    bm.H, bm.W = 48, 64
    folder.mkdir()
    for i in range(n):
        bm.write_trial(folder / f"t{i}.mcap", duration=1.0)
    return folder


@pytest.mark.parametrize("cli", [False, True], ids=["convert()", "the command"])
def test_the_changes_exist_only_while_a_conversion_runs(tmp_path, cli):
    bags = _bags(tmp_path / "bags")
    run = (
        f"""
        from gfvla_cli.main import main
        rc = main(["convert", "trials", {str(bags)!r}, "--map", {str(TOPIC_MAP)!r}, "--out", {str(tmp_path / "out")!r},
                   "--no-progress"], own_process=True)
        assert rc == 0, rc
    """
        if cli
        else f"""
        from pathlib import Path
        from gfvla_conversion.run.convert import ConvertOptions, convert
        convert(ConvertOptions("trials", [Path({str(bags)!r})], Path({str(tmp_path / "out")!r}),
                               topic_map=Path({str(TOPIC_MAP)!r}), progress=False))
    """
    )
    got = _probe(f"""
        from gfvla_conversion import lerobot_changes
        from gfvla_conversion.write import writer
        seen = {{}}
        add = writer.EnrichedDatasetWriter.add_episode
        def spy(self, *a, **k):
            seen["active"] = list(lerobot_changes.active())
            seen["not_own"] = not_own()
            return add(self, *a, **k)
        writer.EnrichedDatasetWriter.add_episode = spy
        before = not_own()
        {textwrap.indent(textwrap.dedent(run), "        ").strip()}
        after = not_own()
        print(json.dumps({{"before": before, "while": seen, "after": after,
                          "real_when_used": deferred_names_are_the_real_objects()}}))
    """)
    assert got["before"] == []
    if (
        cli
    ):  # a process that ends with its conversion keeps the names LeRobot took from stand-ins (it exits next)
        assert [c for c in got["after"] if not c.startswith(("deferred ", "stood-in module "))] == []
    else:
        assert got["after"] == []
    assert got["real_when_used"]
    assert sorted(got["while"]["active"]) == ["depth_quantize", "embed_noop", "image_stats", "rgb_handover"]
    assert {"RunningQuantileStats", "video_utils.Image", "quantize_depth", "embed_images"} <= set(
        got["while"]["not_own"]
    )


def test_a_failed_conversion_leaves_lerobots_own_parts_too(tmp_path):
    from gfvla_conversion import lerobot_changes

    with pytest.raises(RuntimeError, match="stop"), lerobot_changes.installed():
        assert lerobot_changes.active()
        raise RuntimeError("stop")
    assert lerobot_changes.active() == ()


def test_the_context_nests_and_only_the_outermost_exit_restores():
    from gfvla_conversion import lerobot_changes

    with lerobot_changes.installed(only=("embed_noop",)):
        with lerobot_changes.installed():
            assert lerobot_changes.active() == ("embed_noop",)  # the outer entry decides what is replaced
        assert lerobot_changes.active() == ("embed_noop",)
    assert lerobot_changes.active() == ()


def test_an_unknown_change_is_refused_in_one_line():
    from gfvla_conversion import lerobot_changes

    with pytest.raises(ValueError, match="unknown nothing; use image_stats"):
        lerobot_changes.install(["nothing"])


def test_an_untested_lerobot_runs_its_own_code_with_one_warning_line():
    got = _probe("""
        import logging
        from importlib import metadata
        real = metadata.version
        metadata.version = lambda name: "9.9.9" if name == "lerobot" else real(name)
        records = []
        class Keep(logging.Handler):
            def emit(self, record):
                records.append(self.format(record))
        logging.getLogger("gfvla_conversion").addHandler(Keep())
        from gfvla_conversion import lerobot_changes
        with lerobot_changes.installed():
            with lerobot_changes.installed():
                import lerobot.datasets.dataset_writer, lerobot.datasets.video_utils
                lerobot_changes.lerobot_imported()
                active = list(lerobot_changes.active())
                lerobot_changes.conversion_only_process()
                deferred = lerobot_changes.deferred_modules()
                own = not_own()
        print(json.dumps({"active": active, "deferred": deferred, "not_own": own, "warnings": records}))
    """)
    assert got["active"] == [] and got["deferred"] == {} and got["not_own"] == []
    (line,) = got["warnings"]
    assert (
        "\n" not in line and "LeRobot 9.9.9" in line and "0.6.1" in line and "LeRobot's own code runs" in line
    )


# --- (c) a streaming encoder without an attribute the no-drop wait reads
# ------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("missing", ["_frame_queues", "_threads", "_dropped_frames", "_streaming_encoder"])
def test_a_lerobot_encoder_without_an_expected_attribute_stops_the_conversion_in_one_line(tmp_path, missing):
    """A real LeRobotDataset (LeRobot's own writer and streaming encoder) with one attribute under another
    name, as a LeRobot release might call it, converted by the `gfvla convert` command in its own process."""
    bags = _bags(tmp_path / "bags")
    out = tmp_path / "out"
    owner = (
        "dataset_writer.DatasetWriter"
        if missing == "_streaming_encoder"
        else "video_utils.StreamingVideoEncoder"
    )
    code = textwrap.dedent(f"""
        import sys
        from lerobot.datasets import dataset_writer, video_utils
        owner = {owner}
        init = owner.__init__
        def renamed(self, *a, **k):
            init(self, *a, **k)
            if {missing!r} in vars(self):
                vars(self)[{missing!r} + "_renamed"] = vars(self).pop({missing!r})
        owner.__init__ = renamed
        from gfvla_cli.main import main
        sys.exit(main(["convert", "trials", {str(bags)!r}, "--map", {str(TOPIC_MAP)!r}, "--out", {str(out)!r},
                       "--no-progress"], own_process=True))
    """)
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=str(ROOT / "tests")
    )
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert f"`{missing}`" in lines[0] and "lerobot==0.6.1" in lines[0], lines[0]
    assert not out.exists()  # nothing written as if complete: no frame was dropped silently


def test_with_every_attribute_in_place_a_real_conversion_drops_nothing(tmp_path):
    """The same real dataset, its encoder as LeRobot ships it: every frame reaches the videos."""
    import av
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion import lerobot_changes
    from gfvla_conversion.lerobot_changes.streaming_encoder import check_no_drops, streaming_encoder
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    with (
        lerobot_changes.installed(),
        EnrichedDatasetWriter(tmp_path / "d", spec(), engine_config=CONFIG) as w,
    ):
        ep = make_episode(0)
        w.add_episode(ep, analyze(ep.tracks))
        assert isinstance(w._ds, LeRobotDataset)
        enc = streaming_encoder(w._ds)
        assert enc is not None and not any(enc._dropped_frames.values())
        check_no_drops(w._ds, "test")
    (video,) = (tmp_path / "d" / "videos").rglob("*.mp4")
    with av.open(str(video)) as c:
        assert sum(1 for _ in c.decode(c.streams.video[0])) == make_episode(0).num_frames
