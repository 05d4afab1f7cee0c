"""Import the dataset writer's modules (LeRobot: torch, torchvision, HF datasets; seconds of a fresh
interpreter's start) in a background thread while the command does what does not need them: the pre-scan and
reading the first source, mostly C code (mcap decompression, video decoding, OpenCV) that releases the GIL.

The thread only warms `sys.modules`: whoever needs the writer imports it as before. That import waits on
Python's per-module lock while the thread is still importing the module, returns the module once it is there,
and, when the thread's import failed (Python drops a module whose import raised), imports it again and raises
the same error at the same place as a run without the thread would. So an import failure reaches the user as
before, and nothing depends on the thread having run.

A half-imported torch is a hazard of its own: some libraries ask `sys.modules` whether torch is loaded and
then read its attributes (SciPy's array-API layer checks every array against `torch.Tensor`, from the readers'
and the engine's rotation and interpolation code), and torch takes seconds to import. So torch is imported
first, and `wait_for_torch` (called before a source is read) waits until it is complete; the pre-scan, which
needs no SciPy, runs meanwhile.

Two threads importing at once can deadlock on Python's module locks only when each holds a module the other
one needs: Python then hands one of them a partly initialized module or raises its `_DeadlockError`. The
modules both sides load (`SHARED`: the numeric and file-format libraries the readers and the engine use, which
LeRobot's import loads too) are therefore imported in the calling thread before the background thread starts,
so that the two threads then import disjoint sets of modules.

LeRobot's dataset modules are imported without transformers, which they load only for a tokenizer step that a
conversion never builds (`deferred_imports`: 2.9 of the import's 7 s), and, in a process that ends with its
conversion (`conversion_only_process`: the `gfvla convert` command and its worker process), without torchvision.

In such a process the cyclic garbage collector is also paused while the shared modules and then the thread's
are imported, and what the imports created is then frozen (`gc.freeze`): an import makes about a million
long-lived objects, and every collection Python starts while the heap grows walks all of them (0.2-0.3 s of
torch's 1.6 s import, 0.6-1.4 s of LeRobot's dataset modules in a plain interpreter; about 1,200 collections,
12 without them), on the path to the first source, which waits for torch. Frozen objects are never collected,
which in a process that ends with its conversion loses nothing: modules live until exit anyway.
"""

from __future__ import annotations

import gc
import importlib
import logging
import threading

from gfvla_conversion import lerobot_changes
from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
from gfvla_data.errors import GfvlaError

log = logging.getLogger(__name__)

# What the writer needs that a fresh `gfvla convert` process has not loaded yet: torch first (see above).
WRITER_MODULES = ("torch", "lerobot.datasets", "gfvla_conversion.write.writer")
# Loaded both by the writer's modules and by the readers / engine (demos: PyAV; trials: zstd/lz4 mcap chunks;
# the engine: scipy, numba): imported in the calling thread first (see the module docstring).
SHARED_MODULES = (
    "numpy",
    "scipy.linalg",
    "scipy.sparse",
    "scipy.spatial",
    "scipy.special",
    "numba",
    "yaml",
    "av",
    "zstandard",
    "lz4.frame",
    "concurrent.futures",
    "charset_normalizer",
    "gfvla_data.pipeline",
)

_lock = threading.Lock()
_thread: threading.Thread | None = None
_torch_done = threading.Event()  # torch imported (or failed to) by the background thread
_collector_paused = (
    False  # pause the cyclic collector while importing, then freeze (conversion-only processes)
)


def conversion_only_process() -> None:
    """Declare that this process ends when its conversion does: the writer's modules are then imported without
    torchvision and LeRobot's image transforms too (`deferred_imports.IMAGE_TRANSFORMS`: 1.2-1.8 s of each
    process's start), which leaves LeRobot's `DatasetConfig` unparsable by draccus in this process, and with
    the cyclic collector paused, their objects frozen afterwards (see the module docstring). Call it before
    the writer's modules are imported."""
    global _collector_paused
    lerobot_changes.conversion_only_process()
    _collector_paused = True


def _deferred() -> dict[str, frozenset[str]]:
    """What the writer's modules are imported without (`lerobot_changes.deferred_modules`)."""
    return lerobot_changes.deferred_modules()


def _import_all(names: tuple[str, ...], resume_collector: bool = False) -> None:
    try:
        for name in names:
            import_deferring(name, _deferred())
            if name == "torch":
                _torch_done.set()
    except BaseException as exc:  # noqa: BLE001 -- the importing caller raises it again, where it is handled
        log.debug("background import failed (%s); the modules are imported again where they are needed", exc)
    finally:
        _torch_done.set()  # a failed import leaves no half-initialized torch in sys.modules
        if resume_collector:
            _resume_collector()


def _resume_collector() -> None:
    gc.freeze()
    gc.enable()


def torch_pending() -> bool:
    """Whether the background thread is still importing torch (`wait_for_torch` would wait)."""
    return _thread is not None and not _torch_done.is_set()


def wait_for_torch() -> None:
    """Wait while the background thread is importing torch (at once when there is none, or it is done)."""
    if _thread is not None:
        _torch_done.wait()


def start_writer_imports() -> threading.Thread | None:
    """Start importing `WRITER_MODULES` in a daemon thread (once per process; later calls return the same
    thread). Returns None, doing nothing more, when they are all loaded already or a shared module cannot be
    imported (the reader or the writer then raises that error where it imports it)."""
    global _thread
    import sys

    with _lock:
        if _thread is not None:
            return _thread
        if all(name in sys.modules for name in WRITER_MODULES):
            return None
        pause_collector = _collector_paused and gc.isenabled()
        if pause_collector:
            gc.disable()  # until the background thread is done (see the module docstring)
        try:
            for name in SHARED_MODULES:
                importlib.import_module(name)
        except ImportError as exc:
            log.debug("not importing the writer in the background: %s", exc)
            if pause_collector:
                _resume_collector()
            return None
        _thread = threading.Thread(
            target=_import_all, args=(WRITER_MODULES, pause_collector), name="gfvla-import", daemon=True
        )
        _thread.start()
        return _thread


class WriterUnavailable(GfvlaError):
    """The dataset writer's modules (LeRobot and what it imports) cannot be imported: the installation's
    fault, before anything of a chunk is written."""


def writer_class():
    """`EnrichedDatasetWriter`, its modules imported in the calling thread (which waits for the background
    import while it runs). Raises `WriterUnavailable` with the failed import's first line."""
    from gfvla_conversion.common.errors import exception_line

    try:
        for name in WRITER_MODULES:
            import_deferring(name, _deferred())
    except Exception as exc:  # noqa: BLE001 -- any failure of a library's import (ImportError, OSError of a .so)
        raise WriterUnavailable(
            f"LeRobot's dataset writer cannot be imported ({exception_line(exc)}); repair the "
            "installation (make setup) and run the command again"
        ) from exc
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    lerobot_changes.lerobot_imported()  # inside a run: LeRobot's parts that gfvla makes faster, replaced now
    return EnrichedDatasetWriter
