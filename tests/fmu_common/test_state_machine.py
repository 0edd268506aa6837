"""The FMI 2.0 state machine of every Python FMU (the shim, sims/cosim/fmi2_shim/fmi2_shim.c).

Each Python FMU the build produces (Trajectory, CdprPlant, FcnController, MpcController) and a
socket FMU (``cdpr-fcn build-socket --like FcnController.fmu``) is walked through illegal call
sequences with fmpy's low-level FMU2Slave: every illegal call is fmi2Error with ONE log line
naming the call and the state (or the variable); after an error every call but the getters,
fmi2Terminate, fmi2Reset and fmi2FreeInstance is fmi2Error with one line naming the FIRST error;
fmi2Reset brings back a working instance. (The socket FMU has no peer here: it cannot finish
initialization, so the checks that need a stepping instance skip it.)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

FMI2_OK, FMI2_DISCARD, FMI2_ERROR = 0, 2, 3
PYTHON_FMUS = ("Trajectory", "CdprPlant", "FcnController", "MpcController")
SOCKET_FMU = "FcnControllerSocket"
STEP = 0.001  # s: the controllers' sample time (their start value), a valid step for every FMU
# A parameter value that makes fmi2ExitInitializationMode fail, per FMU: (type, name, value)
BAD_PARAMETER = {
    "Trajectory": ("Real", "v_max", math.nan),
    "CdprPlant": ("String", "kinematics", "bogus"),
    "FcnController": ("String", "kinematics", "bogus"),
    "MpcController": ("String", "kinematics", "bogus"),
    SOCKET_FMU: ("Integer", "port", 0),  # no peer listens on port 0: the connection fails
}


@pytest.fixture(scope="module")
def state_fmus(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The Python FMUs of the build plus a socket FMU: {model identifier: path}."""
    import zipfile

    from sims.cosim.shim import CONFIG_NAME
    from sims.hil.build import build_socket_fmu

    shimmed = set()
    for name, path in built_fmus.items():
        with zipfile.ZipFile(path) as z:
            if f"resources/{CONFIG_NAME}" in z.namelist():
                shimmed.add(name)
    # a new Python FMU must be added here (and to BAD_PARAMETER), not skipped silently
    assert shimmed == set(PYTHON_FMUS)
    fmus = {name: built_fmus[name] for name in PYTHON_FMUS}
    sock = build_socket_fmu(built_fmus["FcnController"], tmp_path_factory.mktemp("socket"))
    fmus[sock.stem] = sock
    assert sock.stem == SOCKET_FMU
    return fmus


ALL = (*PYTHON_FMUS, SOCKET_FMU)


def _status(call: Callable, *args: object) -> int:
    with pytest.raises(FMICallException) as info:
        call(*args)
    return info.value.status


def _md(path: Path) -> object:
    from fmpy import read_model_description

    return read_model_description(str(path))


def _first(path: Path, **attrs: str) -> object:
    """The first variable of the FMU whose attributes equal ``attrs``."""
    return next(
        v for v in _md(path).modelVariables if all(getattr(v, k) == val for k, val in attrs.items())
    )


def _new_lines(handle: object, since: int) -> list[str]:
    return [m for _, _, m in handle.messages[since:]]


def _refused_once(handle: object, call: Callable, *args: object) -> str:
    """Call, expect fmi2Error and exactly one logged line; return that line."""
    before = len(handle.messages)
    assert _status(call, *args) == FMI2_ERROR
    lines = _new_lines(handle, before)
    assert len(lines) == 1, lines
    assert "\n" not in lines[0]
    return lines[0]


def _set(handle: object, kind: str, name: str, value: object) -> None:
    setter = getattr(handle.fmu, f"set{kind}")
    setter([handle.vr[name]], [value])


def _run_one_step(handle: object) -> None:
    """A legal sequence: setup, initialization, one step (raises on any failure)."""
    handle.fmu.setupExperiment(startTime=0.0)
    handle.fmu.enterInitializationMode()
    handle.fmu.exitInitializationMode()
    handle.fmu.doStep(0.0, STEP)


@pytest.mark.parametrize("name", ALL)
def test_do_step_before_exit_initialization_mode_is_refused(name, state_fmus, open_fmu) -> None:
    fmu = open_fmu(state_fmus[name])
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()
    line = _refused_once(fmu, fmu.fmu.doStep, 0.0, STEP)
    assert "fmi2DoStep called in state initialization mode" in line
    assert "before fmi2ExitInitializationMode" in line and "allowed in: step complete" in line
    # the refusal is an error like any other: the instance is now in the error state
    again = _refused_once(fmu, fmu.fmu.exitInitializationMode)
    assert "fmi2ExitInitializationMode refused: the instance is in the error state" in again
    assert "fmi2DoStep called in state initialization mode" in again  # the first error
    if name != SOCKET_FMU:
        fmu.fmu.reset()
        _run_one_step(fmu)


@pytest.mark.parametrize("name", ALL)
def test_calls_out_of_their_state_are_refused(name, state_fmus, open_fmu) -> None:
    path = state_fmus[name]
    output = _first(path, causality="output", type="Real")
    cases = [
        # (what to call, expected words of the one line)
        (
            lambda f: f.fmu.exitInitializationMode(),
            "fmi2ExitInitializationMode called in state "
            "instantiated (before fmi2EnterInitializationMode); allowed in: initialization mode",
        ),
        (
            lambda f: f.fmu.getReal([output.valueReference]),
            "fmi2GetReal called in state instantiated",
        ),
        (
            lambda f: f.fmu.setReal([output.valueReference], [1.0]),
            f"fmi2SetReal of "
            f"'{output.name}' (value reference {output.valueReference}; causality output",
        ),
        (lambda f: f.fmu.setInteger([f.vr["_error_code"]], [0]), "fmi2SetInteger of '_error_code'"),
        (lambda f: f.fmu.terminate(), "fmi2Terminate called in state instantiated"),
        (
            lambda f: (f.fmu.enterInitializationMode(), f.fmu.enterInitializationMode()),
            "fmi2EnterInitializationMode called in state initialization mode",
        ),
        (
            lambda f: (f.fmu.enterInitializationMode(), f.fmu.setupExperiment(startTime=0.0)),
            "fmi2SetupExperiment called in state initialization mode",
        ),
        (
            lambda f: (f.fmu.enterInitializationMode(), f.fmu.getReal([99999])),
            "fmi2GetReal: no Real variable has the value reference 99999",
        ),
    ]
    for i, (call, words) in enumerate(cases):
        fmu = open_fmu(path, name=f"case{i}")  # a fresh instance per case (freed by the fixture)
        before = len(fmu.messages)
        with pytest.raises(FMICallException) as info:
            call(fmu)
        assert info.value.status == FMI2_ERROR, words
        lines = _new_lines(fmu, before)
        assert len(lines) == 1 and words in lines[0], (words, lines)


@pytest.mark.parametrize("name", PYTHON_FMUS)
def test_setting_a_fixed_parameter_after_initialization_is_refused(
    name, state_fmus, open_fmu
) -> None:
    path = state_fmus[name]
    fixed = _first(path, causality="parameter", variability="fixed", type="Real")
    fmu = open_fmu(path)
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()
    fmu.fmu.setReal([fixed.valueReference], [float(fixed.start)])  # allowed: initial exact
    fmu.fmu.exitInitializationMode()
    line = _refused_once(fmu, fmu.fmu.setReal, [fixed.valueReference], [float(fixed.start)])
    assert (
        f"fmi2SetReal of '{fixed.name}'" in line
        and "causality parameter, variability fixed" in line
    )
    assert "a fixed parameter can be set only before fmi2ExitInitializationMode" in line
    assert _status(fmu.fmu.doStep, 0.0, STEP) == FMI2_ERROR  # no step after the error


def test_a_tunable_parameter_and_inputs_can_be_set_between_steps(state_fmus, open_fmu) -> None:
    path = state_fmus["MpcController"]
    tunable = _first(path, causality="parameter", variability="tunable", type="Real")
    inp = _first(path, causality="input", type="Real")
    fmu = open_fmu(path)
    _run_one_step(fmu)
    fmu.fmu.setReal([tunable.valueReference, inp.valueReference], [float(tunable.start), 0.0])
    fmu.fmu.doStep(STEP, STEP)
    assert fmu.errors() == []


@pytest.mark.parametrize("name", ALL)
def test_after_an_error_every_call_is_refused_naming_the_first_error(
    name, state_fmus, open_fmu
) -> None:
    path = state_fmus[name]
    kind, bad, value = BAD_PARAMETER[name]
    output = _first(path, causality="output", type="Real")
    try:
        inp = _first(path, causality="input", type="Real")
    except StopIteration:  # Trajectory.fmu has parameters only: a setter of one is refused alike
        inp = _first(path, causality="parameter", type="Real")
    fmu = open_fmu(path)
    fmu.fmu.setupExperiment(startTime=0.0)
    _set(fmu, kind, bad, value)
    fmu.fmu.enterInitializationMode()
    before = len(fmu.messages)
    assert _status(fmu.fmu.exitInitializationMode) == FMI2_ERROR
    slave_lines = [m.splitlines()[0] for m in fmu.errors()[before:]]
    assert slave_lines and "fmi2ExitInitializationMode failed" in slave_lines[0]
    first = slave_lines[0]
    for call, args in (
        (fmu.fmu.doStep, (0.0, STEP)),
        (fmu.fmu.doStep, (STEP, STEP)),
        (fmu.fmu.setReal, ([inp.valueReference], [0.0])),
        (fmu.fmu.exitInitializationMode, ()),
        (fmu.fmu.enterInitializationMode, ()),
        (fmu.fmu.setupExperiment, (False, 0.0, 0.0)),
    ):
        line = _refused_once(fmu, call, *args)
        assert "refused: the instance is in the error state since: " + first in line
    # getters answer for diagnostics (the outputs as they were), terminate is accepted
    before = len(fmu.messages)
    assert len(fmu.fmu.getReal([output.valueReference])) == 1
    assert fmu.fmu.getInteger([fmu.vr["_error_code"]]) == [1]
    fmu.fmu.terminate()
    assert _new_lines(fmu, before) == []
    # ... and still refuses a step after the terminate
    assert _status(fmu.fmu.doStep, 0.0, STEP) == FMI2_ERROR
    # reset: a working instance again (the bad value was the old instance's)
    fmu.fmu.reset()
    if name != SOCKET_FMU:
        _run_one_step(fmu)
        assert len(fmu.fmu.getReal([output.valueReference])) == 1
    else:  # no peer: initialization fails again, with its own first error
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        assert _status(fmu.fmu.exitInitializationMode) == FMI2_ERROR


def test_errors_are_logged_with_logging_off(state_fmus, tmp_path) -> None:
    """FMI 2.0 shows fmi2Error messages whatever loggingOn says; pythonfmu alone drops them."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    from sims.cosim.master import fmi2_callbacks

    path = state_fmus["FcnController"]
    md = _md(path)
    messages: list[tuple[int, str]] = []
    callbacks = fmi2_callbacks(lambda _n, status, _c, text: messages.append((status, text)))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path), unzipdir=str(tmp_path / "x")),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="quiet",
    )
    fmu.instantiate(callbacks=callbacks, loggingOn=False)
    try:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu.setupExperiment(startTime=0.0)
        fmu.setString([vr["kinematics"]], ["bogus"])
        fmu.enterInitializationMode()
        assert _status(fmu.exitInitializationMode) == FMI2_ERROR
        assert any(
            s == FMI2_ERROR and "fmi2ExitInitializationMode failed" in m for s, m in messages
        )
        n = len(messages)
        assert _status(fmu.doStep, 0.0, STEP) == FMI2_ERROR
        assert len(messages) == n + 1 and "fmi2DoStep refused" in messages[-1][1]
    finally:
        fmu.freeInstance()


def test_fmu_state_restores_the_state_machine(state_fmus, open_fmu) -> None:
    """A state saved in step complete and restored after an error leaves the error state;
    its serialized form round-trips."""
    path = state_fmus["Trajectory"]
    output = _first(path, causality="output", type="Real")
    fmu = open_fmu(path)
    _run_one_step(fmu)
    saved = fmu.fmu.getFMUstate()
    fmu.fmu.doStep(STEP, STEP)
    expected = fmu.fmu.getReal([output.valueReference])
    blob = fmu.fmu.serializeFMUstate(saved)
    assert _status(fmu.fmu.enterInitializationMode) == FMI2_ERROR  # out of state: error
    fmu.fmu.setFMUstate(saved)  # back to step complete at t = STEP
    fmu.fmu.doStep(STEP, STEP)
    assert fmu.fmu.getReal([output.valueReference]) == expected
    fmu.fmu.freeFMUstate(saved)
    restored = fmu.fmu.deSerializeFMUstate(blob)
    fmu.fmu.setFMUstate(restored)
    fmu.fmu.doStep(STEP, STEP)
    assert fmu.fmu.getReal([output.valueReference]) == expected
    fmu.fmu.freeFMUstate(restored)
