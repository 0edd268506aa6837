"""The fault supervisor through the FMI interface, for both controller FMUs (FcnController.fmu
and FcnControllerNative.fmu): its variables, a fault logged once, on_fault = "error" as
fmi2Error with the FMI state machine kept, and a bad parameter refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from cdpr import inverse_kinematics, ipanema_mini
from cdpr.forces import home_pretension

ROBOT = ipanema_mini()
M = ROBOT.m
F = [f"f[{i}]" for i in range(1, M + 1)]
L_CMD = [f"l_cmd[{i}]" for i in range(1, M + 1)]
T = ROBOT.cycle_time


@pytest.fixture(params=["FcnController", "FcnControllerNative"])
def controller(request, built_fmus: dict[str, Path]) -> Path:
    return built_fmus[request.param]


def _start(inst, on_fault: str | None = None) -> None:
    inst.initialize({"on_fault": on_fault} if on_fault is not None else None)


def _step(inst, k: int, f: np.ndarray) -> None:
    inst.set(**dict(zip(F, f, strict=True)))
    inst.fmu.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)


def _outputs(inst) -> tuple[int, int, bool, bool]:
    vr = inst.vr
    fault, cable = inst.fmu.getInteger([vr["fault"], vr["fault_cable"]])
    active, limited = inst.fmu.getBoolean([vr["fcn_active"], vr["limited"]])
    return fault, cable, bool(active), bool(limited)


def test_a_dead_sensor_falls_back_and_is_logged_once(open_fmu, controller):
    inst = open_fmu(controller)
    _start(inst)
    assert _outputs(inst) == (0, 0, True, False)  # Initialization Mode's values held
    f = home_pretension(ROBOT)
    l_ik = inverse_kinematics(ROBOT, ROBOT.spatial_pose(ROBOT.home), "pulley").l
    for k in range(10):
        _step(inst, k, f)
    assert _outputs(inst) == (0, 0, True, False)
    dead = f.copy()
    dead[3] = 0.0
    _step(inst, 10, dead)
    assert _outputs(inst)[:3] == (4, 4, False)  # a jump on cable 4: FCN off
    for k in range(11, 11 + 150):  # 150 ms: beyond t_fallback (100 ms)
        _step(inst, k, dead)
    # the jump is an event; the constant 0 N is no frozen fault while nothing winds the cables
    # (FCN's beta was ~0 at home): still in fallback, t_recover (0.5 s) not over
    fault, cable, active, _ = _outputs(inst)
    assert (fault, cable, active) == (0, 0, False)
    np.testing.assert_allclose(inst.real(*L_CMD), l_ik, rtol=0, atol=1e-12)  # back in IK
    logged = [m for _, _, m in inst.messages if "fault" in m and "cable 4" in m]
    assert len(logged) == 1, inst.messages
    assert "falling back to inverse kinematics" in logged[0]


def test_on_fault_error_is_fmi2error_and_the_state_machine_holds(open_fmu, controller):
    inst = open_fmu(controller)
    _start(inst, on_fault="error")
    f = home_pretension(ROBOT)
    _step(inst, 0, f)
    bad = f.copy()
    bad[1] = 4.0 * ROBOT.f_max  # at full scale: out of range
    with pytest.raises(FMICallException):
        _step(inst, 1, bad)
    assert any("cable 2" in m and "on_fault" in m for m in inst.errors()), inst.messages
    with pytest.raises(FMICallException):  # no step after its own error
        _step(inst, 2, f)


@pytest.mark.parametrize(
    ("name", "value", "message"), [("n_frozen", 0, "n_frozen"), ("n_lost", -2, "n_lost")]
)
def test_a_bad_supervisor_parameter_is_refused_by_name(open_fmu, controller, name, value, message):
    inst = open_fmu(controller)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.setInteger([inst.vr[name]], [value])
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert any(message in m for m in inst.errors()), inst.messages


def test_unknown_on_fault_is_refused(open_fmu, controller):
    inst = open_fmu(controller)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.setString([inst.vr["on_fault"]], ["panic"])
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert any("on_fault" in m for m in inst.errors()), inst.messages
