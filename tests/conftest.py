"""Shared fixtures: the project's FMUs, built once per test session.

``built_fmus`` builds every FMU of ``sims.cosim.build.FMUS`` (model identifier -> path);
``glue_probe_fmu`` builds the test-only ``GlueProbe.fmu`` (tests/fmu_common/glue_probe_slave.py);
``open_fmu`` instantiates an FMU with fmpy, records its log messages and frees it at teardown.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

# pytest (prepend import mode) put this folder, tests/, on sys.path to import this conftest. The
# test folders are named like the packages (tests/cdpr, tests/fmu_common, tests/sims, ...) and
# have no __init__.py, so with tests/ on sys.path "import cdpr" would find tests/cdpr as an empty
# namespace package before the installed package. Take it off again: nothing else needs it.
_TESTS_DIR = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if str(Path(p or ".").resolve()) != _TESTS_DIR]


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """All registry FMUs, built into a session temp dir: {model identifier: path}."""
    from sims.cosim.build import build_all

    paths = build_all(tmp_path_factory.mktemp("fmus"))
    return {p.stem: p for p in paths}


@pytest.fixture(scope="session")
def glue_probe_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test-only GlueProbe.fmu, built with the project's build pipeline."""
    from sims.cosim.build import FmuSpec, build_fmu

    spec = FmuSpec("tests/fmu_common/glue_probe_slave.py", ("fmu_common",))
    return build_fmu(spec, tmp_path_factory.mktemp("probe_fmu"))


@dataclass
class OpenFmu:
    """An instantiated FMU (``fmu``), its variables by name and the log messages it produced."""

    fmu: object
    vr: dict[str, int]
    messages: list[tuple[int, str, str]] = field(default_factory=list)

    def set(self, **values: float) -> None:
        """Set Real variables by name."""
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def real(self, *names: str) -> list[float]:
        """Get Real variables by name."""
        return self.fmu.getReal([self.vr[n] for n in names])

    def errors(self) -> list[str]:
        """Messages logged with status error (3) or worse."""
        return [m for status, _, m in self.messages if status >= 3]

    def initialize(
        self,
        strings: dict[str, str] | None = None,
        ints: dict[str, int] | None = None,
        **reals: float,
    ) -> None:
        """setupExperiment(0), Initialization Mode with these values set, then leave it."""
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (strings or {}).items():
            self.fmu.setString([self.vr[name]], [value])
        for name, value in (ints or {}).items():
            self.fmu.setInteger([self.vr[name]], [value])
        if reals:
            self.set(**reals)
        self.fmu.exitInitializationMode()


#: every FMI callback structure handed to an FMU, kept for the life of the process: an FMU
#: binary may keep the logger it was last given in a C global (pythonfmu's wrapper does), and a
#: later FMU logging an error through a freed callback crashes the process (SIGSEGV, seen with gdb)
_CALLBACKS_KEEP_ALIVE: list[object] = []


@pytest.fixture
def open_fmu(tmp_path: Path) -> Iterator[Callable[..., OpenFmu]]:
    """Factory: ``open_fmu(path, name="inst")`` -> an instantiated, not yet initialized FMU."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from sims.cosim.master import fmi2_callbacks

    opened: list[OpenFmu] = []

    def factory(path: Path, name: str = "inst") -> OpenFmu:
        md = read_model_description(str(path))
        unzip = extract(str(path), unzipdir=str(tmp_path / f"{path.stem}_{name}"))
        fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        handle = OpenFmu(fmu, {v.name: v.valueReference for v in md.modelVariables})

        callbacks = fmi2_callbacks(
            lambda _name, status, category, text: handle.messages.append((status, category, text))
        )
        _CALLBACKS_KEEP_ALIVE.append(callbacks)
        fmu.instantiate(callbacks=callbacks, loggingOn=True)
        opened.append(handle)
        return handle

    yield factory
    for handle in reversed(opened):
        handle.fmu.freeInstance()
