"""Import LeRobot's dataset modules without importing transformers.

`import lerobot.datasets` (LeRobot 0.6.1) reaches `lerobot.processor.tokenizer_processor`, whose module body runs
`from transformers import AutoProcessor, AutoTokenizer`. That line is 40 % of the whole import on a 2-core machine
(about 2.9 of 7 s: transformers' own import, its model registry, scikit-learn, scans of every installed
distribution), paid by every `gfvla convert` process for two names that module uses only in
`AutoTokenizer.from_pretrained(...)` / `AutoProcessor.from_pretrained(...)` when a tokenizer step is built, which a
conversion never does.

`import_deferring_transformers(name)` imports a module while a stand-in is registered as `transformers` in
`sys.modules`. Its `AutoProcessor` and `AutoTokenizer` are `DeferredName`s: each stands for `transformers.<name>`
and imports the real transformers the first time anything is asked of it, so `AutoTokenizer.from_pretrained(p)`
through it returns what the real class returns. Anything else asked of the stand-in (another name, `__version__`, a
submodule to import, from any thread) imports the real transformers at once and answers from it. The stand-in leaves
`sys.modules` when the import ends, whether it succeeded or not; a later `import transformers` is the real one.

When transformers is already imported (or a stand-in is registered by another thread's import), or is not
installed, the module is imported as it is.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types
from typing import Any

DEFERRED_NAMES = frozenset({"AutoProcessor", "AutoTokenizer"})

# Guards only the swaps of `sys.modules['transformers']`, never an import: a thread that holds a module's import
# lock and asks the stand-in for something must not wait for an import that may need that module.
_swap_lock = threading.Lock()


def _real_transformers() -> types.ModuleType:
    """The real transformers, imported now if needed (the stand-in, if registered, is taken out first)."""
    with _swap_lock:
        if isinstance(sys.modules.get("transformers"), _StandIn):
            del sys.modules["transformers"]
    return importlib.import_module("transformers")


class DeferredName:
    """`transformers.<name>`, imported when first used: attribute access, calls and isinstance checks go to the
    real object."""

    __slots__ = ("_name", "_target")

    def __init__(self, name: str):
        self._name = name
        self._target: Any = None

    def _resolve(self) -> Any:
        if self._target is None:
            self._target = getattr(_real_transformers(), self._name)
        return self._target

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._resolve(), attr)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._resolve()(*args, **kwargs)

    def __instancecheck__(self, obj: Any) -> bool:
        return isinstance(obj, self._resolve())

    def __subclasscheck__(self, cls: type) -> bool:
        return issubclass(cls, self._resolve())

    def __repr__(self) -> str:
        state = "imported" if self._target is not None else "not imported yet"
        return f"<transformers.{self._name}, {state}>"


class _RealPath:
    """The stand-in's `__path__`: there, so that `from transformers import AutoTokenizer` takes the name from the
    stand-in instead of looking for a submodule of that name; read (a submodule is being imported), it is the real
    package's search path, the real transformers imported first."""

    def _path(self) -> list[str]:
        return list(_real_transformers().__path__)

    def __iter__(self):
        return iter(self._path())

    def __len__(self) -> int:
        return len(self._path())

    def __getitem__(self, i):
        return self._path()[i]

    def __contains__(self, item) -> bool:
        return item in self._path()

    def __repr__(self) -> str:
        return "<transformers' __path__, read when a submodule is imported>"


class _StandIn(types.ModuleType):
    """What `sys.modules['transformers']` holds while a module is imported by `import_deferring_transformers`."""

    def __init__(self, spec: importlib.machinery.ModuleSpec):
        super().__init__("transformers")
        # What scans of `sys.modules` read (importlib.util.find_spec, inspect.getmodule), as the real module has
        # them; `__path__` imports the real package when a submodule is imported (`_RealPath`).
        self.__spec__ = spec
        self.__file__ = spec.origin
        self.__loader__ = spec.loader
        self.__package__ = "transformers"
        self.__path__ = _RealPath()

    def __getattr__(self, name: str) -> Any:
        if name in DEFERRED_NAMES and sys.modules.get("transformers") is self:
            return DeferredName(name)
        return getattr(_real_transformers(), name)


def import_deferring_transformers(name: str) -> types.ModuleType:
    """`importlib.import_module(name)`, with transformers' `AutoProcessor` / `AutoTokenizer` deferred (see the
    module docstring). Raises what the import raises."""
    if name in sys.modules:
        return importlib.import_module(name)
    try:
        spec = importlib.util.find_spec("transformers")
    except (ImportError, ValueError):
        spec = None
    stand_in = None
    with _swap_lock:
        if spec is not None and "transformers" not in sys.modules:
            stand_in = _StandIn(spec)
            sys.modules["transformers"] = stand_in
    try:
        return importlib.import_module(name)
    finally:
        if stand_in is not None:
            with _swap_lock:
                if sys.modules.get("transformers") is stand_in:
                    del sys.modules["transformers"]
