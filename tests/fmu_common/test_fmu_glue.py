"""fmu_common.FmuSlave behaviours, checked through a real FMU (GlueProbe.fmu) driven by fmpy.

The FMU is built by the project's pipeline, so the FMI shim (sims/cosim/shim.py) is in front of
pythonfmu's binary: the glue's error state is reported as fmi2Error (tests/fmu_common/test_shim.py
checks the shim itself).
"""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

FMI2_ERROR = 3


def _init(probe, **params: float) -> None:
    probe.fmu.setupExperiment(startTime=0.0)
    probe.fmu.enterInitializationMode()
    if params:
        probe.set(**params)
    probe.fmu.exitInitializationMode()


def _step_fails(probe, t: float, h: float) -> FMICallException:
    with pytest.raises(FMICallException) as info:
        probe.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    return info.value


def test_probe_fmu_validates(glue_probe_fmu) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(glue_probe_fmu)) == []


def test_exception_in_step_is_logged_and_reported_not_fatal(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe)
    probe.fmu.doStep(0.0, 0.01)
    probe.set(u=-1.0)
    exc = _step_fails(probe, 0.01, 0.01)
    assert exc.status == FMI2_ERROR  # the shim maps the glue's error state to fmi2Error
    (message,) = probe.errors()
    assert "fmi2DoStep failed: ValueError: u must be >= 0, got -1.0" in message
    assert "Traceback" in message
    assert not any(status == 4 for status, _, _ in probe.messages)  # never fmi2Fatal
    # The error is sticky, like fmi2Error: setters and later steps are refused (fmi2Error) ...
    with pytest.raises(FMICallException) as info:
        probe.set(u=1.0)
    assert info.value.status == FMI2_ERROR
    assert _step_fails(probe, 0.01, 0.01).status == FMI2_ERROR
    # (the FMI shim refuses it and names the first error)
    assert "in the error state since: [inst] fmi2DoStep failed: ValueError" in probe.errors()[-1]
    # ... but the instance can still be read, and is freed by the fixture without crashing.
    assert len(probe.real("u")) == 1


def test_reset_clears_the_error_state(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe, u=-1.0)
    _step_fails(probe, 0.0, 0.01)
    probe.fmu.reset()
    _init(probe, u=2.0)
    probe.fmu.doStep(0.0, 0.01)
    assert probe.real("u") == [2.0]


def test_nan_input_is_rejected_with_its_name(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe)
    probe.set(**{"w[2]": math.nan})
    _step_fails(probe, 0.0, 0.01)
    assert "input w is not finite at 1-based index [2]" in probe.errors()[0]


def test_error_in_setter_is_logged_and_fails_the_next_step(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe)
    with pytest.raises(FMICallException) as info:  # an Integer variable: the FMI shim refuses
        probe.fmu.setReal([probe.vr["samples"]], [3.0])
    assert info.value.status == FMI2_ERROR
    assert "fmi2SetReal: no Real variable has the value reference" in probe.errors()[0]
    _step_fails(probe, 0.0, 0.01)


def test_error_in_initialize_is_logged_and_fails_the_first_step(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    with pytest.raises(FMICallException) as info:
        _init(probe, gain=-1.0)
    assert info.value.status == FMI2_ERROR
    assert "fmi2ExitInitializationMode failed: ValueError: gain must be > 0" in probe.errors()[0]
    _step_fails(probe, 0.0, 0.01)


def test_step_size_must_be_a_multiple_of_the_sample_time(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe)
    probe.fmu.doStep(0.0, 0.03)
    assert probe.fmu.getInteger([probe.vr["samples"]]) == [3]
    _step_fails(probe, 0.03, 0.015)
    assert "0.015 s is not a whole multiple of the fixed sample time 0.01 s" in probe.errors()[0]


def test_state_restore_repeats_a_step_bit_identically(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe, u=0.5)
    for k in range(3):
        probe.fmu.doStep(k * 0.01, 0.01)
    state = probe.fmu.getFMUstate()
    probe.fmu.doStep(0.03, 0.02)
    first = probe.real("y") + [float(probe.fmu.getInteger([probe.vr["samples"]])[0])]
    probe.fmu.doStep(0.05, 0.02)
    later = probe.real("y")
    assert later != first[:1]  # the hidden random walk moves: a restore is needed to repeat
    probe.fmu.setFMUstate(state)
    probe.fmu.doStep(0.03, 0.02)
    again = probe.real("y") + [float(probe.fmu.getInteger([probe.vr["samples"]])[0])]
    assert again == first  # bit-identical, not approximately equal
    # The same through serialization (canSerializeFMUstate).
    blob = probe.fmu.serializeFMUstate(state)
    probe.fmu.freeFMUstate(state)
    probe.fmu.doStep(0.05, 0.07)
    restored = probe.fmu.deSerializeFMUstate(blob)
    probe.fmu.setFMUstate(restored)
    probe.fmu.doStep(0.03, 0.02)
    assert probe.real("y") + [float(probe.fmu.getInteger([probe.vr["samples"]])[0])] == first
    probe.fmu.freeFMUstate(restored)


def test_restoring_a_state_from_before_an_error_clears_it(open_fmu, glue_probe_fmu) -> None:
    probe = open_fmu(glue_probe_fmu)
    _init(probe, u=1.0)
    state = probe.fmu.getFMUstate()
    probe.set(u=-1.0)
    _step_fails(probe, 0.0, 0.01)
    probe.fmu.setFMUstate(state)
    probe.fmu.doStep(0.0, 0.01)
    assert probe.real("u") == [1.0]
    probe.fmu.freeFMUstate(state)


def test_two_instances_of_one_fmu_are_independent(open_fmu, glue_probe_fmu) -> None:
    a, b = open_fmu(glue_probe_fmu, "a"), open_fmu(glue_probe_fmu, "b")
    for probe in (a, b):
        probe.fmu.setupExperiment(startTime=0.0)
        probe.fmu.enterInitializationMode()
        probe.fmu.setInteger([probe.vr["seed"]], [7])
        probe.fmu.exitInitializationMode()
        probe.fmu.doStep(0.0, 0.05)
    assert a.real("y") == b.real("y")  # same seed, separate Python objects
    b.fmu.doStep(0.05, 0.05)
    assert a.real("y") != b.real("y")
    b.set(u=-1.0)
    _step_fails(b, 0.1, 0.05)  # b's error must not affect a
    a.fmu.doStep(0.05, 0.05)
    assert a.errors() == [] and len(b.errors()) == 1
