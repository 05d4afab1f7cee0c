"""Every change gfvla makes to LeRobot's (and PIL's, torchvision's, transformers') behaviour, in one room.

While a conversion runs, four parts of LeRobot 0.6.1 are replaced by parts that give the same result faster
(`docs/architecture.md` lists each, why, and the test that proves the result is LeRobot's own):

    image_stats     LeRobot's per-frame image statistics (`RunningQuantileStats`) in one compiled pass
    depth_quantize  LeRobot's depth quantization for uint16 frames, looked up in a table LeRobot's function fills
    rgb_handover    PIL's `Image` in LeRobot's video module: RGB arrays reach PyAV as their own bytes
    embed_noop      LeRobot's per-episode `embed_images` map, skipped where it changes nothing

`install()` puts them in place and `uninstall()` puts LeRobot's own back; a conversion run enters
`installed()` (`gfvla_conversion.run.convert.convert` and the run's worker steps), so they are absent before
it starts and after it returns, and a process that uses gfvla as a library without converting never sees them.
The context nests (only the outermost entry installs and its exit uninstalls) and may be entered from several
threads. Tests and benchmarks use the same switch.

Two more changes are not replacements: `deferred_imports` imports LeRobot's dataset modules with stand-ins for
modules they import but a conversion never uses (transformers; in a conversion-only process torchvision and
LeRobot's image transforms), in `sys.modules` only while that import runs. A name LeRobot's modules took from
a stand-in (transformers' `AutoTokenizer` and `AutoProcessor`) stands for the real object and imports it when
first used; when the run ends (`uninstall()`) each is swapped for the real object where its module is imported
by then, and the others stay until first used, so that a conversion never pays transformers' import. In a
process that ends with its conversion (`conversion_only_process()`: the `gfvla convert` command and its
workers) they are left as they are. And `streaming_encoder` reads the private attributes of LeRobot's
streaming encoder that the no-drop wait needs, stopping the conversion with one line when one is missing.

Under a LeRobot version the changes were not tested with (`version.TESTED_LEROBOT`), none is made: LeRobot's
own code runs and one warning line says so.
"""

from __future__ import annotations

import importlib
import sys
import threading
import types
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

from gfvla_conversion.lerobot_changes import version
from gfvla_conversion.lerobot_changes.deferred_imports import DEFERRED, IMAGE_TRANSFORMS

# The modules of this room that replace a part of LeRobot, each with replace(), restore() and replaced().
# Imported when first used: the command line imports this room before LeRobot, and image_stats compiles with numba.
REPLACEMENTS = ("image_stats", "depth_quantize", "rgb_handover", "embed_noop")


def for_encoding(streaming: bool) -> tuple[str, ...]:
    """What a run replaces for its way of encoding: everything with LeRobot's streaming encoder (whose threads
    are what the statistics, the depth table and the RGB hand-over speed up), only the embed skip with its
    batch encoding (kept for measurement)."""
    return tuple(REPLACEMENTS) if streaming else ("embed_noop",)


def replacement(name: str) -> types.ModuleType:
    """The module of this room that replaces LeRobot's part `name`."""
    return importlib.import_module(f"{__name__}.{name}")


_lock = threading.RLock()
_depth = 0  # entries of `installed()` not yet left
_installed: tuple[str, ...] = ()  # what install() replaced
_wanted: tuple[str, ...] | None = (
    None  # inside installed(now=False): what to replace once LeRobot is imported
)
_conversion_only = False  # the process ends with its conversion (see conversion_only_process)


def conversion_only_process() -> None:
    """Declare that this process ends when its conversion does: LeRobot's modules may then be imported without
    torchvision and LeRobot's image transforms too (`deferred_modules`), and the names they took from
    stand-ins are left as they are when the run ends (the process exits next)."""
    global _conversion_only
    _conversion_only = True


def install(only: Iterable[str] | None = None) -> tuple[str, ...]:
    """Replace LeRobot's parts named in `only` (default: all of `REPLACEMENTS`); returns the names replaced,
    none under a LeRobot version the changes were not tested with. Calling it again replaces what is named."""
    global _installed
    names = tuple(REPLACEMENTS) if only is None else tuple(only)
    unknown = sorted(set(names) - set(REPLACEMENTS))
    if unknown:
        raise ValueError(
            f"lerobot_changes.install: unknown {', '.join(unknown)}; use {', '.join(REPLACEMENTS)}"
        )
    if not version.tested():
        return ()
    with _lock:
        for name in names:
            replacement(name).replace()
        _installed = tuple(n for n in REPLACEMENTS if n in set(_installed) | set(names))
        return names


def _imported_replacements() -> list[types.ModuleType]:
    """The replacing modules imported so far (one never imported has replaced nothing); imports neither them
    nor LeRobot, so that leaving a run whose LeRobot import failed raises nothing new."""
    return [m for name in REPLACEMENTS if (m := sys.modules.get(f"{__name__}.{name}")) is not None]


def uninstall() -> None:
    """LeRobot's own parts back in place, whatever was replaced."""
    global _installed
    with _lock:
        for module in _imported_replacements():
            if module.replaced():
                module.restore()
        _installed = ()
        if not _conversion_only and "lerobot" in sys.modules:
            from gfvla_conversion.lerobot_changes.deferred_imports import resolve_stand_ins

            resolve_stand_ins()


def active() -> tuple[str, ...]:
    """The names of LeRobot's parts replaced now (looked up where LeRobot looks them up)."""
    with _lock:
        return tuple(m.__name__.rpartition(".")[2] for m in _imported_replacements() if m.replaced())


@contextmanager
def installed(only: Iterable[str] | None = None, *, now: bool = True) -> Iterator[None]:
    """Inside: LeRobot's parts named in `only` (default: all) replaced; on leaving the outermost entry,
    LeRobot's own again. `now=False`: replaced only when the run has imported LeRobot's writer modules and
    calls `lerobot_imported()` (a conversion imports them in a background thread, with stand-ins, while it
    reads its first source: importing them here would take seconds and import transformers)."""
    global _depth, _wanted
    with _lock:
        if _depth == 0:
            _wanted = tuple(REPLACEMENTS) if only is None else tuple(only)
            if now:
                install(_wanted)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _wanted = None
                uninstall()


def lerobot_imported() -> None:
    """Where a run has just imported LeRobot's writer modules: inside `installed()`, replace what it names
    (again for every writer; nothing outside a run)."""
    with _lock:
        if _wanted is not None:
            install(_wanted)


def deferred_modules() -> dict[str, frozenset[str]]:
    """The stand-ins LeRobot's dataset modules are imported with (`deferred_imports.import_deferring`):
    transformers' names, and in a process that ends with its conversion (`conversion_only_process`)
    torchvision's and LeRobot's image transforms' too; none under a LeRobot version the changes were not tested with."""
    if not version.tested():
        return {}
    return {**DEFERRED, **IMAGE_TRANSFORMS} if _conversion_only else dict(DEFERRED)
