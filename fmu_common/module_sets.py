"""Each Python FMU runs its own build's code and data, also beside FMUs of other builds.

Why: pythonfmu 0.7 runs every Python FMU of a process in one interpreter, and Python caches
modules by name in ``sys.modules``. Without care, the second build's ``CdprPlant.fmu`` (built for
another robot, or from another version of the project) loaded in the same process would run the
FIRST build's ``fmu_common``/``cdpr``/``plant_fmu``, and read the first build's ``robot.toml``.

What pythonfmu does (0.7.0's Linux binary, checked with a probe FMU): at every ``fmi2Instantiate``
it inserts the FMU's ``resources/`` folder at ``sys.path[0]``, imports the module named in
``resources/slavemodule.txt`` (the slave script) and executes the script's code again in that
module's namespace -- one namespace per script name, shared by all FMUs whose script has that
name -- then takes the slave class from the namespace and instantiates it.

Design (the simplest found that is correct for imports at load time, imports inside functions and
FMU state serialization):

* The slave script asks :func:`slave_class` for its class. That finds the FMU's resources folder
  (``sys.path[0]``, which pythonfmu has just set; a folder with ``slavemodule.txt``) and its
  *module set*: the project packages bundled there (every package folder in ``resources/`` but
  ``pythonfmu``) imported from that folder. Sets are keyed by the folder's content (SHA-256 of the
  bundled packages' files and of ``robot.toml``): the same FMU extracted twice (fmpy extracts
  afresh for every ``simulate_fmu``) shares one set, a different build gets its own.
* A set is loaded with its packages' names removed from ``sys.modules`` and its folder first on
  ``sys.path``; afterwards ``sys.modules`` is given back what it held: the project modules a host
  imported itself (the project's master and tests do) stay the host's, untouched. No set ever
  stays in ``sys.modules``, so no FMU call has to swap modules (a swap costs about 5 us; a plant
  step through fmpy about 30 us).
* Imports inside functions (``from cdpr import ipanema_mini`` in a method, a relative import of a
  submodule not yet loaded) would look the name up in ``sys.modules``. Every module of a set
  carries the set in its globals (``__cdpr_fcn_module_set__``), and ``builtins.__import__`` is
  wrapped once per process: an import from a module of a set that names one of its packages is
  answered from that set (a submodule not yet loaded is loaded into the set from its folder);
  every other import goes straight to the original (one dict lookup more).
* ``pickle`` finds a class through ``sys.modules[cls.__module__]``. The two FMU state
  serialization calls of the slave class (``_fmu_state_to_bytes``, ``_fmu_state_from_bytes``) run
  with the set put into ``sys.modules`` for their duration.
* numba: kernels are cached by the content of their sources (:mod:`cdpr.jit`), so each set runs
  the machine code of its own sources. Compiling, or loading from numba's cache, imports the
  kernel's module by name (to rebuild its environment): the ``compile`` of each kernel of a set
  (a module-level numba dispatcher) runs with the set active, once per signature. A kernel
  that raised an exception would have numba look its class up by module name at run time; the
  project's kernels raise none (they return status codes).

Limits (documented, not handled): ``importlib.import_module`` called by FMU code at run time
bypasses ``__import__``; while a set is briefly in ``sys.modules`` (loading, a submodule loaded
later, state serialization; under a process-wide lock) an import of a project package by a host
thread sees the set's modules; ``pythonfmu`` itself is shared (the first copy imported); a set
whose folder was deleted is replaced by a fresh load at the next instantiate (instances still
running on the old set keep it, but cannot load a submodule they had not loaded).

The build bundles this file as the top-level module :data:`BUNDLED_NAME` in each FMU's
``resources/``, so that a script can import it before any project package. The first copy
imported in a process serves all FMUs (it is keyed by that name); it imports only the standard
library.
"""

from __future__ import annotations

import builtins
import hashlib
import importlib
import importlib.util
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = [
    "BUNDLED_NAME",
    "KEEP_ALIVE",
    "MARK",
    "ModuleSet",
    "module_set",
    "module_set_of",
    "slave_class",
]

BUNDLED_NAME = "cdpr_fcn_module_sets"
"""Module name of this file in an FMU's ``resources/`` (see :mod:`sims.cosim.build`)."""

MARK = "__cdpr_fcn_module_set__"
"""Global of every module of a set: the :class:`ModuleSet` it belongs to."""

SLAVE_MODULE_FILE = "slavemodule.txt"  # pythonfmu writes it into every FMU's resources/
ROBOT_FILE = "robot.toml"  # fmu_common.built_robot.BUILT_ROBOT_FILE (no import: stdlib only)
_NOT_PROJECT = frozenset({"pythonfmu", "__pycache__"})

# pythonfmu 0.7 executes the FMU's script in its module namespace at every fmi2Instantiate and
# then drops one reference to that module dict, which it only borrowed: after enough instances the
# dict is freed and the interpreter corrupted. Each script appends its globals() here at every
# execution, which gives that reference back (8 bytes per instance).
KEEP_ALIVE: list[dict] = []

_LOCK = threading.RLock()
_SETS: dict[str, ModuleSet] = {}  # content key -> set
_KEYS: dict[str, str] = {}  # resources folder -> content key
_original_import = builtins.__import__


def _content_key(folder: Path, packages: tuple[str, ...]) -> str:
    """SHA-256 over the bundled packages' files (relative path and bytes) and robot.toml."""
    h = hashlib.sha256()
    for pkg in packages:
        for root, dirs, files in os.walk(folder / pkg):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            for name in sorted(files):
                if name.endswith((".pyc", ".pyo")):
                    continue
                path = Path(root, name)
                h.update(str(path.relative_to(folder)).encode() + b"\0")
                h.update(path.read_bytes())
    robot = folder / ROBOT_FILE
    if robot.is_file():
        h.update(ROBOT_FILE.encode() + b"\0" + robot.read_bytes())
    return h.hexdigest()


def _packages(folder: Path) -> tuple[str, ...]:
    """The project packages bundled in a resources folder."""
    return tuple(
        sorted(
            p.name
            for p in folder.iterdir()
            if p.name not in _NOT_PROJECT and (p / "__init__.py").is_file()
        )
    )


class ModuleSet:
    """The project packages of one build, imported from one resources folder.

    Attributes
    ----------
    folder : the resources folder they were imported from.
    packages : the top-level package names the set owns.
    key : the content key (module docstring).
    modules : {module name: module} of the set's modules loaded so far.
    """

    def __init__(self, folder: Path, packages: tuple[str, ...], key: str) -> None:
        self.folder = folder
        self.packages = frozenset(packages)
        self.key = key
        self.modules: dict[str, ModuleType] = {}
        self._patched: set[type] = set()

    def __repr__(self) -> str:
        return f"ModuleSet({str(self.folder)!r}, {sorted(self.packages)}, key={self.key[:12]})"

    def owns(self, name: str) -> bool:
        """Whether module ``name`` belongs to one of the set's packages."""
        return name.partition(".")[0] in self.packages

    @contextmanager
    def active(self) -> Iterator[None]:
        """Put the set into ``sys.modules`` (its folder first on ``sys.path``) for the block;
        modules imported meanwhile under its package names join the set; afterwards
        ``sys.modules`` holds what it held before."""
        with _LOCK:
            saved = {n: m for n, m in list(sys.modules.items()) if self.owns(n)}
            for n in saved:
                del sys.modules[n]
            sys.modules.update(self.modules)
            sys.path.insert(0, str(self.folder))
            try:
                yield
            finally:
                sys.path.remove(str(self.folder))
                for n, m in list(sys.modules.items()):
                    if self.owns(n):
                        del sys.modules[n]
                        if n not in self.modules and isinstance(m, ModuleType):
                            self._adopt(n, m)
                sys.modules.update(saved)

    def _adopt(self, name: str, module: ModuleType) -> None:
        """Make ``module`` a member: mark it, and let its numba kernels compile (or load from
        numba's cache) with the set active (numba imports a kernel's module by name then)."""
        self.modules[name] = module
        module.__dict__[MARK] = self
        for value in list(module.__dict__.values()):
            py_func = getattr(value, "py_func", None)  # a numba Dispatcher defined here
            if getattr(py_func, "__module__", None) == name and callable(
                getattr(value, "compile", None)
            ):
                value.compile = self._activating(value.compile)

    def _activating(self, fn: Any) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            with self.active():
                return fn(*args, **kwargs)

        return call

    def import_(
        self,
        name: str,
        globals: dict[str, Any],
        locals: Any,
        fromlist: tuple[str, ...] | list[str] | None,
        level: int,
    ) -> ModuleType:
        """``__import__`` for a module of this set (module docstring)."""
        absolute = name
        if level:
            package = globals.get("__package__") or globals.get("__name__", "")
            absolute = importlib.util.resolve_name("." * level + name, package)
        if not self.owns(absolute):
            return _original_import(name, globals, locals, fromlist, level)
        module = self.modules.get(absolute)
        if module is not None:
            if not fromlist:
                return self.modules[absolute.partition(".")[0]]
            if all(f == "*" or hasattr(module, f) for f in fromlist):
                return module
        with self.active():  # not loaded yet (a submodule, or a fromlist submodule)
            return _original_import(name, globals, locals, fromlist, level)

    def slave_class(self, module: str, name: str) -> type:
        """Class ``name`` of module ``module`` of this set (loaded if need be), its FMU state
        serialization run with the set in ``sys.modules`` (for pickle)."""
        loaded = self.modules.get(module)
        if loaded is None:
            with self.active():
                loaded = importlib.import_module(module)
        cls = getattr(loaded, name)
        if cls not in self._patched:
            _serialize_in(self, cls)
            self._patched.add(cls)
        return cls


def _serialize_in(ms: ModuleSet, cls: type) -> None:
    """Make ``cls``'s FMU state (de)serialization run with ``ms`` active (pickle looks classes up
    by module name). ``cls`` belongs to ``ms`` alone, so patching it touches no other build."""
    to_bytes = cls._fmu_state_to_bytes  # type: ignore[attr-defined]
    from_bytes = cls._fmu_state_from_bytes  # type: ignore[attr-defined]

    def _fmu_state_to_bytes(state: Any) -> bytes:
        with ms.active():
            return to_bytes(state)

    def _fmu_state_from_bytes(data: bytes) -> Any:
        with ms.active():
            return from_bytes(data)

    cls._fmu_state_to_bytes = staticmethod(_fmu_state_to_bytes)  # type: ignore[attr-defined]
    cls._fmu_state_from_bytes = staticmethod(_fmu_state_from_bytes)  # type: ignore[attr-defined]


def _import(
    name: str,
    globals: dict[str, Any] | None = None,
    locals: Any = None,
    fromlist: tuple[str, ...] | list[str] | None = (),
    level: int = 0,
) -> ModuleType:
    """``builtins.__import__`` while sets exist: a set's modules import from their set."""
    ms = globals.get(MARK) if globals is not None else None
    if ms is None:
        return _original_import(name, globals, locals, fromlist, level)
    return ms.import_(name, globals, locals, fromlist, level)


_import.cdpr_fcn_module_sets = True  # type: ignore[attr-defined]


def _install_import_hook() -> None:
    global _original_import
    current = builtins.__import__
    if getattr(current, "cdpr_fcn_module_sets", False):
        return
    _original_import = current
    builtins.__import__ = _import


def module_set(folder: str | Path) -> ModuleSet:
    """The module set of an FMU's resources folder: shared with an earlier folder of the same
    content, else new (its modules are loaded on demand)."""
    folder = Path(folder).resolve()
    with _LOCK:
        key = _KEYS.get(str(folder))
        if key is None:
            key = _KEYS[str(folder)] = _content_key(folder, _packages(folder))
        ms = _SETS.get(key)
        if ms is None or not ms.folder.is_dir():
            ms = _SETS[key] = ModuleSet(folder, _packages(folder), key)
            _install_import_hook()
        return ms


def module_set_of(module: ModuleType) -> ModuleSet | None:
    """The set a module belongs to (None: not loaded by :func:`slave_class`)."""
    return module.__dict__.get(MARK)


def slave_class(module: str, name: str) -> type:
    """The slave class ``name`` of ``module``, from this FMU's own build (module docstring).

    Called by a slave script while pythonfmu instantiates the FMU (``sys.path[0]`` is the FMU's
    resources folder). Elsewhere -- pythonfmu's builder importing the script from the source
    tree or from its staging folder -- a plain import.
    """
    folder = Path(sys.path[0]) if sys.path and sys.path[0] else None
    if folder is None or not (folder / SLAVE_MODULE_FILE).is_file():
        return getattr(importlib.import_module(module), name)
    return module_set(folder).slave_class(module, name)
