"""The FMI shim (sims/cosim/shim.py, sims/cosim/fmi2_shim/fmi2_shim.c) in front of pythonfmu's
Linux binary.

Driven through fmpy's FMU2Slave: fmi2Error for exceptions (with the message through the FMI
logger, a surviving process and a freeable instance), fmi2Discard for StepRejected, unchanged
results and FMU state otherwise, and the exported symbols of the shim library.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from fmu_common import ERROR_CODE_VARIABLE
from sims.cosim import shim
from sims.cosim.build import FmuSpec, build_fmu, validate

FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL = 2, 3, 4
PYTHONFMU_BINARIES = Path(sys.modules["pythonfmu"].__file__).parent / "resources" / "binaries"
PYTHONFMU_LINUX = PYTHONFMU_BINARIES / "linux64" / "libpythonfmu-export.so"


@pytest.fixture(scope="module")
def shim_probe_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ShimProbe.fmu (tests/fmu_common/shim_probe_slave.py), built by the project's pipeline."""
    spec = FmuSpec("tests/fmu_common/shim_probe_slave.py", ("fmu_common",))
    return build_fmu(spec, tmp_path_factory.mktemp("shim_probe"))


@dataclass
class Instance:
    """An instantiated FMU with its variables by name and the messages of its FMI logger."""

    fmu: object
    vr: dict[str, int]
    messages: list[tuple[int, str]] = field(default_factory=list)
    keep_alive: list[object] = field(default_factory=list)

    def init(self, **reals: float) -> None:
        """Setup, enter initialization, set Real values, exit initialization."""
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if reals:
            self.fmu.setReal([self.vr[k] for k in reals], list(reals.values()))
        self.fmu.exitInitializationMode()

    def real(self, name: str) -> float:
        """One Real variable."""
        return self.fmu.getReal([self.vr[name]])[0]


def instantiate(fmu_path: Path, unzip_dir: Path, name: str = "inst") -> Instance:
    """Extract and instantiate ``fmu_path`` with logging on; the caller frees it."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from sims.cosim.master import fmi2_callbacks

    md = read_model_description(str(fmu_path))
    unzip = extract(str(fmu_path), unzipdir=str(unzip_dir))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    inst = Instance(fmu, {v.name: v.valueReference for v in md.modelVariables})

    callbacks = fmi2_callbacks(lambda _n, status, _c, text: inst.messages.append((status, text)))
    inst.keep_alive.append(callbacks)
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    return inst


def _status(call, *args) -> int:  # noqa: ANN001
    with pytest.raises(FMICallException) as info:
        call(*args)
    return info.value.status


def _unshimmed(fmu: Path, out: Path) -> Path:
    """A copy of the shimmed ``fmu`` with pythonfmu's binary back in place (as built)."""
    ident = fmu.stem
    binary, original = f"binaries/linux64/{ident}.so", f"binaries/linux64/{ident}_pythonfmu.so"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename in (binary, f"resources/{shim.CONFIG_NAME}"):
                continue
            data = src.read(item.filename)
            if item.filename == original:
                item.filename = binary
            dst.writestr(item, data)
    return out


def _exported_fmi2(library: Path) -> set[str]:
    out = subprocess.run(
        ["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True, check=True
    ).stdout
    return {line.split()[-1] for line in out.splitlines() if line.split()[-1].startswith("fmi2")}


needs_nm = pytest.mark.skipif(shutil.which("nm") is None, reason="nm (binutils) not installed")


# --- the library ---------------------------------------------------------------------------------


@needs_nm
@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc)")
def test_source_compiles_warning_free_and_exports_every_fmi2_function(tmp_path: Path) -> None:
    library = shim.compile_shim(tmp_path / "fmi2_shim.so", cc="cc")  # -Wall -Wextra -Werror
    exported = _exported_fmi2(library)
    assert exported == _exported_fmi2(PYTHONFMU_LINUX)  # pythonfmu's 34: co-simulation + common
    assert len(exported) == 34 and "fmi2DoStep" in exported and "fmi2SetTime" not in exported


@needs_nm
def test_prebuilt_library_exports_the_same_and_matches_the_source() -> None:
    assert _exported_fmi2(shim.PREBUILT_SHIM) == _exported_fmi2(PYTHONFMU_LINUX)
    # Rebuild with `make -C sims/cosim/fmi2_shim` after changing fmi2_shim.c.
    assert shim.PREBUILT_SOURCE_HASH.read_text().strip() == shim.source_hash()


def test_shimmed_fmu_layout_and_validation(shim_probe_fmu: Path) -> None:
    from fmpy import read_model_description

    with zipfile.ZipFile(shim_probe_fmu) as z:
        assert z.read("binaries/linux64/ShimProbe.so") == shim.shim_binary()
        assert z.read("binaries/linux64/ShimProbe_pythonfmu.so") == PYTHONFMU_LINUX.read_bytes()
        win = PYTHONFMU_BINARIES / "win64" / "pythonfmu-export.dll"
        assert z.read("binaries/win64/ShimProbe.dll") == win.read_bytes()  # no shim on Windows
        config = z.read(f"resources/{shim.CONFIG_NAME}").decode()
    md = read_model_description(str(shim_probe_fmu))
    (code,) = [v for v in md.modelVariables if v.name == ERROR_CODE_VARIABLE]
    assert (code.type, code.causality, code.variability) == ("Integer", "local", "discrete")
    assert f"error_code_vr={code.valueReference}\n" in config
    # the state machine's variable table: one line per variable, FMI 2.0 defaults applied
    assert (
        f"var=I {code.valueReference} local discrete calculated {ERROR_CODE_VARIABLE}\n" in config
    )
    (u,) = [v for v in md.modelVariables if v.name == "u"]
    assert f"var=R {u.valueReference} input continuous " in config
    assert config.count("\nvar=") == len(md.modelVariables)
    assert "original=ShimProbe_pythonfmu.so\n" in config
    path, soname = shim.libpython()
    assert f"libpython={path}\n" in config and f"libpython_soname={soname}\n" in config
    assert validate(shim_probe_fmu) == []


def test_installing_twice_keeps_the_original(shim_probe_fmu: Path, tmp_path: Path) -> None:
    copy = shutil.copy(shim_probe_fmu, tmp_path / "ShimProbe.fmu")
    shim.install_shim(Path(copy))
    with zipfile.ZipFile(copy) as z:
        names = z.namelist()
        assert z.read("binaries/linux64/ShimProbe_pythonfmu.so") == PYTHONFMU_LINUX.read_bytes()
    assert len(names) == len(set(names)) == len(zipfile.ZipFile(shim_probe_fmu).namelist())
    assert validate(Path(copy)) == []


# --- status mapping ------------------------------------------------------------------------------


def test_exception_is_fmi2error_logged_and_the_instance_can_be_freed(
    shim_probe_fmu: Path, tmp_path: Path
) -> None:
    inst = instantiate(shim_probe_fmu, tmp_path / "a")
    inst.init()
    inst.fmu.doStep(0.0, 0.05)
    inst.fmu.setReal([inst.vr["u"]], [-1.0])
    assert _status(inst.fmu.doStep, 0.05, 0.05) == FMI2_ERROR
    errors = [m for s, m in inst.messages if s == FMI2_ERROR]
    assert "fmi2DoStep failed: ValueError: u must be >= 0, got -1.0" in errors[0]
    assert not any(s == FMI2_FATAL for s, _ in inst.messages)
    assert _status(inst.fmu.doStep, 0.05, 0.05) == FMI2_ERROR  # sticky until reset
    assert inst.real("y") == pytest.approx(0.05)  # getters still work
    inst.fmu.freeInstance()
    # The process survives and the FMU can be instantiated again.
    again = instantiate(shim_probe_fmu, tmp_path / "b")
    again.init()
    again.fmu.doStep(0.0, 0.05)
    assert again.real("y") == pytest.approx(0.05) and again.messages == []
    again.fmu.freeInstance()


def test_step_rejected_is_fmi2discard_and_a_smaller_step_succeeds(
    shim_probe_fmu: Path, tmp_path: Path
) -> None:
    inst = instantiate(shim_probe_fmu, tmp_path / "a")
    try:
        inst.init(u=2.0)
        assert _status(inst.fmu.doStep, 0.0, 0.5) == FMI2_DISCARD
        assert any(
            s == FMI2_DISCARD and "rejected (retry with a smaller step)" in m
            for s, m in inst.messages
        )
        inst.fmu.doStep(0.0, 0.05)  # not sticky: the retry with a smaller step works
        assert inst.real("y") == 0.1
        assert inst.fmu.getInteger([inst.vr[ERROR_CODE_VARIABLE]]) == [0]
    finally:
        inst.fmu.freeInstance()


def test_errors_in_initialization_and_setters_are_fmi2error(
    shim_probe_fmu: Path, tmp_path: Path
) -> None:
    inst = instantiate(shim_probe_fmu, tmp_path / "a")
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        # A Boolean value for a Real: the shim's variable table has no Boolean at that reference.
        assert _status(inst.fmu.setBoolean, [inst.vr["u"]], [True]) == FMI2_ERROR
        assert "fmi2SetBoolean: no Boolean variable has the value reference" in inst.messages[0][1]
        inst.fmu.reset()  # clears the error state
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.fmu.setReal([inst.vr["u"]], [float("nan")])  # inputs are checked at the end ...
        assert _status(inst.fmu.exitInitializationMode) == FMI2_ERROR  # ... of initialization
        assert "input u is not finite" in inst.messages[-1][1]
    finally:
        inst.fmu.freeInstance()


def test_python_exception_outside_the_glue_is_fmi2error_and_the_instance_can_be_freed(
    shim_probe_fmu: Path, tmp_path: Path
) -> None:
    inst = instantiate(shim_probe_fmu, tmp_path / "a")
    inst.init()
    # An unknown value reference is the shim's fmi2Error (pythonfmu would raise: fatal) ...
    assert _status(inst.fmu.getReal, [9999]) == FMI2_ERROR
    assert "fmi2GetReal: no Real variable has the value reference 9999" in inst.messages[-1][1]
    inst.fmu.reset()  # ... an ordinary error: reset brings the instance back
    inst.init()
    # Bytes that are not a pickled state: the exception escapes pythonfmu's deserialization,
    # which reports fmi2Fatal after releasing the instance's Python objects; the shim reports
    # fmi2Error ... (first byte: the shim's state-machine byte, step complete)
    with pytest.raises(FMICallException) as info:
        inst.fmu.deSerializeFMUstate(b"\x04 not a pickle")
    assert info.value.status == FMI2_ERROR
    assert any(s == FMI2_FATAL and "Fatal py exception" in m for s, m in inst.messages)
    # ... and refuses everything but fmi2FreeInstance from then on (no use of freed objects).
    for call, args in ((inst.fmu.doStep, (0.0, 0.05)), (inst.fmu.reset, ())):
        assert _status(call, *args) == FMI2_ERROR
        assert "refused: a Python exception escaped this instance earlier" in inst.messages[-1][1]
    assert _status(inst.fmu.getReal, [inst.vr["y"]]) == FMI2_ERROR
    inst.fmu.freeInstance()
    again = instantiate(shim_probe_fmu, tmp_path / "b")
    again.init()
    again.fmu.doStep(0.0, 0.05)
    assert again.real("y") == pytest.approx(0.05)
    again.fmu.freeInstance()


# --- unchanged behaviour -------------------------------------------------------------------------


def _run(inst: Instance) -> list[float]:
    """A fixed scenario with state save/restore and serialization; the outputs seen."""
    seen: list[float] = []
    inst.init(u=0.25)
    for k in range(3):
        inst.fmu.doStep(k * 0.01, 0.01)
        seen.append(inst.real("y"))
    state = inst.fmu.getFMUstate()
    inst.fmu.doStep(0.03, 0.02)
    seen.append(inst.real("y"))
    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.setFMUstate(state)
    inst.fmu.doStep(0.03, 0.02)
    seen.append(inst.real("y"))
    inst.fmu.freeFMUstate(state)
    restored = inst.fmu.deSerializeFMUstate(blob)
    inst.fmu.doStep(0.05, 0.05)
    inst.fmu.setFMUstate(restored)
    inst.fmu.doStep(0.03, 0.02)
    seen.append(inst.real("y"))
    inst.fmu.freeFMUstate(restored)
    seen += [float(n) for n in inst.fmu.getInteger([inst.vr["samples"]])]
    return seen


def test_normal_steps_and_fmu_state_are_bit_identical_to_pythonfmu(
    glue_probe_fmu: Path, tmp_path: Path
) -> None:
    plain = _unshimmed(glue_probe_fmu, tmp_path / "GlueProbe.fmu")
    results = []
    for fmu, where in ((glue_probe_fmu, "shimmed"), (plain, "plain")):
        inst = instantiate(fmu, tmp_path / where)
        try:
            results.append(_run(inst))
        finally:
            inst.fmu.freeInstance()
    shimmed, unshimmed = results
    assert shimmed == unshimmed  # exactly, not approximately
    assert shimmed[3] == shimmed[4] == shimmed[5]  # the restores repeat the step


def test_prebuilt_shim_is_used_without_a_compiler(
    monkeypatch: pytest.MonkeyPatch, shim_probe_fmu: Path, tmp_path: Path
) -> None:
    copy = _unshimmed(shim_probe_fmu, tmp_path / "ShimProbe.fmu")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(shim.shutil, "which", lambda name: None)
    shim.shim_binary.cache_clear()
    try:
        shim.install_shim(copy)
    finally:
        shim.shim_binary.cache_clear()
    with zipfile.ZipFile(copy) as z:
        assert z.read("binaries/linux64/ShimProbe.so") == shim.PREBUILT_SHIM.read_bytes()
    inst = instantiate(copy, tmp_path / "p")
    try:
        inst.init()
        inst.fmu.doStep(0.0, 0.05)
        assert inst.real("y") == pytest.approx(0.05)
        assert _status(inst.fmu.doStep, 0.05, 0.5) == FMI2_DISCARD
    finally:
        inst.fmu.freeInstance()


def test_variable_table_applies_the_fmi2_defaults() -> None:
    """Missing causality/variability/initial get FMI 2.0's defaults (section 2.2.7)."""
    xml = b"""<fmiModelDescription><CoSimulation modelIdentifier="M"/><ModelVariables>
      <ScalarVariable name="p" valueReference="3" causality="parameter" variability="fixed">
        <Real start="1"/></ScalarVariable>
      <ScalarVariable name="y" valueReference="4" causality="output"><Real/></ScalarVariable>
      <ScalarVariable name="k" valueReference="5" variability="constant">
        <Integer start="2"/></ScalarVariable>
      <ScalarVariable name="u" valueReference="6" causality="input" variability="discrete">
        <Boolean start="false"/></ScalarVariable>
      <ScalarVariable name="e" valueReference="7" causality="parameter" variability="tunable">
        <Enumeration declaredType="T" start="1"/></ScalarVariable>
      <ScalarVariable name="a b" valueReference="8" initial="approx"><String start=""/>
        </ScalarVariable>
    </ModelVariables></fmiModelDescription>"""
    identifier, error_vr, table = shim._model_info(xml)
    assert (identifier, error_vr) == ("M", None)
    assert table == [
        ("R", 3, "parameter", "fixed", "exact", "p"),
        ("R", 4, "output", "continuous", "calculated", "y"),
        ("I", 5, "local", "constant", "exact", "k"),
        ("B", 6, "input", "discrete", "none", "u"),
        ("I", 7, "parameter", "tunable", "exact", "e"),
        ("S", 8, "local", "continuous", "approx", "a b"),
    ]
    assert (
        "\nvar=S 8 local continuous approx a b\n"
        in shim._config("M_pythonfmu.so", None, table).decode()
    )
