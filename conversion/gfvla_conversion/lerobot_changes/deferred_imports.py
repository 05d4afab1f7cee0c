"""Import LeRobot's dataset modules without transformers, which they import only for code a conversion never runs.

`import lerobot.datasets` (LeRobot 0.6.1) costs about 7 s of one core on a 2-core machine, and every
`gfvla convert` process pays it before it can write. 2.9 s of it is one line:
`lerobot.processor.tokenizer_processor` runs `from transformers import AutoProcessor, AutoTokenizer`
(transformers' own import, its model registry, scikit-learn, scans of every installed distribution), and uses
the two names only in `AutoTokenizer.from_pretrained(...)` / `AutoProcessor.from_pretrained(...)` when a
tokenizer step is built.

The next largest part is torchvision (1.2-1.8 s, most of it `torch._dynamo`, which `torchvision.ops` imports),
which LeRobot's dataset modules import for code a conversion never runs either: `lerobot.configs.default`
takes `ImageTransformsConfig` from `lerobot.transforms` (torchvision's v2 transforms) as the type and default
factory of `DatasetConfig.image_transforms`, `lerobot.datasets.factory` takes `ImageTransforms`, `io_utils`
takes `torchvision.transforms` and `hil_processor` `torchvision.transforms.functional`, all used only in
functions that build a training set. `IMAGE_TRANSFORMS` stands in for those, with one cost: `DatasetConfig`'s
field then keeps the stand-in as its type for the rest of the process, which draccus cannot parse
(`TrainPipelineConfig` from a command line). So it is only for processes that end with their conversion
(`background_import.conversion_only_process`).

`import_deferring(name)` imports a module while a stand-in is registered in `sys.modules` under each module
name of `DEFERRED` (or the table it is given). A stand-in's listed names are `DeferredName`s: each stands for
the real object and imports its module the first time anything is asked of it (an attribute, a call, an
isinstance check), so `AutoTokenizer.from_pretrained(p)` through it returns what the real class returns.
Anything else asked of a stand-in (another name, `__version__`, a submodule to import, from any thread)
imports the real module at once and answers from it. The stand-ins leave `sys.modules` when the import ends,
whether it succeeded or not; a later import of those modules is the real one.

A stand-in for a submodule (`torchvision.transforms.functional`) is what its stood-in parent gives for the
name, so `import torchvision.transforms.functional as F` binds F to it; any later use of F imports the real
module. Finding a submodule's spec imports no parent package.

A module that is already imported, not installed, or stood in for by another thread's import is left alone,
and so is a submodule whose stood-in-for parent is already imported.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import sys
import threading
import types
from typing import Any

# top-level module -> the names of it that the writer's imports take without using them
DEFERRED: dict[str, frozenset[str]] = {
    "transformers": frozenset({"AutoProcessor", "AutoTokenizer"}),
    # installed with lerobot[diffusion]: LeRobot's optimizer schedulers take `get_scheduler` (diffusers' import pulls
    # in torch._dynamo) only for a training run's "diffuser" scheduler
    "diffusers": frozenset(),
    "diffusers.optimization": frozenset({"get_scheduler"}),
}
# ... and those of torchvision and LeRobot's image transforms; only for a process that ends with its conversion
IMAGE_TRANSFORMS: dict[str, frozenset[str]] = {
    "lerobot.transforms": frozenset({"ImageTransformsConfig", "ImageTransforms"}),
    "torchvision": frozenset(),
    "torchvision.transforms": frozenset(),
    "torchvision.transforms.functional": frozenset(),
}

# Guards only the swaps of `sys.modules` entries, never an import: a thread that holds a module's import lock
# and asks a stand-in for something must not wait for an import that may need that module.
_swap_lock = threading.Lock()


def _real(module: str) -> types.ModuleType:
    """The real `module`, imported now if needed (its stand-in, if registered, is taken out first)."""
    with _swap_lock:
        if isinstance(sys.modules.get(module), _StandIn):
            del sys.modules[module]
    return importlib.import_module(module)


class DeferredName:
    """`<module>.<name>`, imported when first used: attribute access, calls and isinstance checks go to the
    real object."""

    __slots__ = ("_module", "_name", "_target")

    def __init__(self, module: str, name: str):
        self._module, self._name = module, name
        self._target: Any = None

    def _resolve(self) -> Any:
        if self._target is None:
            self._target = getattr(_real(self._module), self._name)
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
        return f"<{self._module}.{self._name}, {state}>"


class _RealPath:
    """A package stand-in's `__path__`: there, so that `from transformers import AutoTokenizer` takes the name
    from the stand-in instead of looking for a submodule of that name; read (a submodule is being imported),
    it is the real package's search path, the real package imported first."""

    def __init__(self, module: str):
        self._module = module

    def _path(self) -> list[str]:
        return list(_real(self._module).__path__)

    def __iter__(self):
        return iter(self._path())

    def __len__(self) -> int:
        return len(self._path())

    def __getitem__(self, i):
        return self._path()[i]

    def __contains__(self, item) -> bool:
        return item in self._path()

    def __repr__(self) -> str:
        return f"<{self._module}'s __path__, read when a submodule is imported>"


class _StandIn(types.ModuleType):
    """What `sys.modules[<module>]` holds while a module is imported by `import_deferring`."""

    def __init__(self, spec: importlib.machinery.ModuleSpec, names: frozenset[str]):
        super().__init__(spec.name)
        # What scans of `sys.modules` read (importlib.util.find_spec, inspect.getmodule), as the real module
        # has them; a package's `__path__` imports the real package when a submodule is imported (`_RealPath`).
        self.__spec__ = spec
        self.__file__ = spec.origin
        self.__loader__ = spec.loader
        self.__package__ = spec.parent if spec.submodule_search_locations is None else spec.name
        if spec.submodule_search_locations is not None:
            self.__path__ = _RealPath(spec.name)
        self._deferred_names = names

    def __getattr__(self, name: str) -> Any:
        if sys.modules.get(self.__name__) is self:  # still registered: the import is under way
            if name in self._deferred_names:
                return DeferredName(self.__name__, name)
            child = sys.modules.get(f"{self.__name__}.{name}")
            if isinstance(child, _StandIn):
                return child  # a stood-in submodule
        if name == "__path__":  # asked of a module that is no package: `from m import x` asks it of every m
            raise AttributeError(name)
        return getattr(_real(self.__name__), name)


def _find_spec(module: str) -> importlib.machinery.ModuleSpec | None:
    """`module`'s spec, found without importing it or, for a submodule, its parent package (where the parent
    is not imported yet, the submodule is looked for in the parent's own search path)."""
    try:
        parent, _, _ = module.rpartition(".")
        if not parent or parent in sys.modules:
            return importlib.util.find_spec(module)
        parent_spec = _find_spec(parent)
        if parent_spec is None or parent_spec.submodule_search_locations is None:
            return None
        return importlib.machinery.PathFinder.find_spec(module, parent_spec.submodule_search_locations)
    except (ImportError, ValueError):
        return None


def import_deferring(name: str, deferred: dict[str, frozenset[str]] = DEFERRED) -> types.ModuleType:
    """`importlib.import_module(name)`, with the names of `deferred` stood in for (see the module docstring).
    Raises what the import raises."""
    if name in sys.modules:
        return importlib.import_module(name)
    specs = {m: _find_spec(m) for m in deferred if m not in sys.modules}
    stand_ins: dict[str, _StandIn] = {}
    with _swap_lock:
        for module, spec in specs.items():  # parents before their submodules
            parent = module.rpartition(".")[0]
            if parent in sys.modules and parent not in stand_ins and parent in deferred:
                continue  # its parent package is imported for real: so is the submodule, when asked for
            if spec is not None and module not in sys.modules:
                stand_ins[module] = sys.modules[module] = _StandIn(spec, deferred[module])
    try:
        return importlib.import_module(name)
    finally:
        with _swap_lock:
            for module, stand_in in stand_ins.items():
                if sys.modules.get(module) is stand_in:
                    del sys.modules[module]


def _imported(module: str) -> bool:
    return module in sys.modules and not isinstance(sys.modules[module], _StandIn)


def resolve_stand_ins() -> int:
    """Put the real object wherever a LeRobot module holds a stand-in (a `DeferredName`, or a stood-in module
    bound by `import`) whose module is imported by now; returns how many were replaced. One whose module is
    not imported stays, to import it when first used (importing transformers here would cost its 3 s for
    nothing). What `DatasetConfig` took as a field type during a conversion-only import is not reachable this
    way: `lerobot_changes` calls this only in processes that go on after their conversion."""
    count = 0
    for name, module in list(sys.modules.items()):
        if module is None or not (name == "lerobot" or name.startswith("lerobot.")):
            continue
        for attr, value in list(vars(module).items()):
            if isinstance(value, DeferredName) and (value._target is not None or _imported(value._module)):
                setattr(module, attr, value._resolve())
            elif isinstance(value, _StandIn) and _imported(value.__name__):
                setattr(module, attr, sys.modules[value.__name__])
            else:
                continue
            count += 1
    return count
