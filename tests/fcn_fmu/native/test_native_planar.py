"""FcnControllerNative.fmu for a planar robot (issue 20): the shipped 4-cable KNTU robot, n = 3
(x, y, rotation c about z), embedded as spatial (x_des[1..6] with z = a = b = 0).

* the interface is sized from it (f, l_cmd[1..4], alpha/beta[1..1], x_des[1..6]), config.h
  gives the C code FCN_N 3 and FCN_DOF_ROWS 0, 1, 5, fmpy validates it, the record says n = 3;
* open loop it gives fcn_fmu.algorithm.FcnController's outputs, and FcnController.fmu built for
  the same robot gives the same outputs as the native FMU (the harness of the 7- and 12-cable
  robots, test_native_any_m, and its tolerances);
* closed loop with the project's plant its cable forces are the Python controller's, and a
  0.1 mm change of one anchor shows the comparison can fail;
* a desired pose with z, a or b other than 0 is an fmi2Error naming the input, in
  Initialization Mode and in fmi2DoStep; an anchor out of the plane is refused naming it;
* the C core compiled alone with FCN_N = 3 for planar robots with m = 5 (the 2 x 2 closed form)
  and m = 6 (the Jacobi SVD) equals the Python controller.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from fcn_core_binding import CoreController, compile_core
from fcn_native_harness import (
    TOLERANCES,
    Inputs,
    assert_equivalent,
    closed_loop_forces,
    open_slave,
    run_algorithm,
    run_controller_fmu,
)
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from cdpr import shipped_robot
from cdpr.robot import ROBOT_FILES
from fcn_fmu.algorithm import FcnController
from fcn_fmu.native.interface import built_for
from fcn_fmu.native.package import validate

PLANAR_FILE = ROBOT_FILES["kntu_planar"]
ROBOT = shipped_robot("kntu_planar")
DT = ROBOT.cycle_time


@pytest.fixture(scope="module")
def planar_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FcnControllerNative.fmu for the KNTU planar robot, with its linux64 binary."""
    from fcn_fmu.native import build_native_fmu

    return build_native_fmu(tmp_path_factory.mktemp("native_planar"), PLANAR_FILE)


@pytest.fixture(scope="module")
def planar_python_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FcnController.fmu (pythonfmu) built for the KNTU planar robot by the build pipeline."""
    from sims.cosim.build import FMUS, build_fmu

    spec = next(s for s in FMUS if s.script == "fcn_fmu/fcn_controller_fmu.py")
    return build_fmu(spec, tmp_path_factory.mktemp("python_planar"), robot_file=PLANAR_FILE)


def planar_inputs(steps: int, robot=ROBOT) -> Inputs:
    """x_des(t) moving in x, y and c only (up to 0.3 m, 0.2 m, 0.3 rad: KNTU's workspace
    interior); f(t) about f_ref inside [f_min, f_max] in the first half of every 0.2 s (p = 1)
    and beyond them in the second half (p > 1)."""
    t = np.arange(steps) * DT
    x = np.zeros((steps, 6))
    x[:, 0] = 0.3 * np.sin(2 * np.pi * 1.0 * t)
    x[:, 1] = 0.2 * np.sin(2 * np.pi * 0.7 * t) - 0.05 * t
    x[:, 5] = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    span = robot.f_max - robot.f_min
    swing = np.where((t % 0.2) < 0.1, 0.2 * span, 0.8 * span)
    f = robot.f_ref + swing[:, None] * np.sin(
        2 * np.pi * 5.0 * t[:, None] + 0.7 * np.arange(robot.m)
    )
    return Inputs(x, f, np.full(steps, robot.f_ref))


def test_interface_is_sized_for_the_planar_robot(planar_fmu: Path) -> None:
    assert validate(planar_fmu) == []
    md = read_model_description(str(planar_fmu))
    names = [v.name for v in md.modelVariables]

    def count(base: str) -> int:
        return sum(1 for n in names if n.startswith(base + "["))

    m, k = ROBOT.m, ROBOT.m - ROBOT.n
    assert (m, k) == (4, 1)
    sizes = (count("x_des"), count("f"), count("l_cmd"), count("alpha"), count("beta"))
    assert sizes == (6, m, m, k, k)
    assert [v.valueReference for v in md.modelVariables] == list(range(len(names)))
    with zipfile.ZipFile(planar_fmu) as zf:
        config = zf.read("sources/config.h").decode()
        record = built_for(zf.read("modelDescription.xml"))
    assert "#define FCN_M 4\n" in config and "#define FCN_N 3\n" in config
    assert "#define FCN_DOF_ROWS 0, 1, 5\n" in config
    assert record["n"] == "3" and record["m"] == "4"


def test_the_mini_build_stays_spatial(native_fmu: Path) -> None:
    config = zipfile.ZipFile(native_fmu).read("sources/config.h").decode()
    assert "#define FCN_N 6\n" in config and "#define FCN_DOF_ROWS 0, 1, 2, 3, 4, 5\n" in config


@pytest.mark.parametrize("settings", [{}, {"enable_fcn": False}, {"T_f": 0.0, "K_p": 0.4}])
def test_open_loop_matches_the_algorithm(planar_fmu: Path, tmp_path: Path, settings) -> None:
    inputs = planar_inputs(400)
    native = run_controller_fmu(planar_fmu, inputs, tmp_path, parameters=settings)
    algorithm_settings = {k: v for k, v in settings.items()}
    python = run_algorithm(inputs, robot=ROBOT, **algorithm_settings)
    assert np.any(python["p"] == 1.0) and np.any(python["p"] > 1.5)  # both regimes of Eq. 12
    if settings.get("enable_fcn", True):
        assert np.max(np.abs(python["beta[1]"])) > 0.1  # the PID is active
    assert_equivalent(native, python, f"{ROBOT.name} {settings}: FMU vs algorithm")


def test_python_and_native_fmus_agree(
    planar_fmu: Path, planar_python_fmu: Path, tmp_path: Path
) -> None:
    assert validate(planar_python_fmu) == []
    md = read_model_description(str(planar_python_fmu))
    assert sum(1 for v in md.modelVariables if v.name.startswith("alpha[")) == 1
    inputs = planar_inputs(300)
    python = run_controller_fmu(planar_python_fmu, inputs, tmp_path / "py")
    native = run_controller_fmu(planar_fmu, inputs, tmp_path / "c")
    assert_equivalent(native, python, f"{ROBOT.name}: native vs Python FMU")
    assert np.abs(native["init"] - python["init"]).max() <= TOLERANCES["l_cmd"]


def _closed_loop(fmu: Path | None, unzip: Path, steps: int, **params: float) -> np.ndarray:
    """The controller (the FMU in fmpy, or the Python algorithm for None) and CdprPlant in a
    1 ms loop along a planar motion; the plant's cable forces, (steps, m)."""
    from fcn_fmu.native.interface import native_interface
    from plant_fmu.model import CdprPlant

    plant = CdprPlant(ROBOT)
    # a tenth of the open-loop motion: the 5 kg platform at up to 0.1 * 0.3 (2 pi)^2 = 1.2 m/s^2
    # needs about 6 N, so the cables stay taut
    x = planar_inputs(steps).x_des * 0.1
    T_f = float(next(v.start for v in native_interface(ROBOT) if v.name == "T_f"))
    return closed_loop_forces(ROBOT, plant, x, fmu, unzip, params, T_f)


# test_native_any_m's bound: 1e-9 N holds only if the loops are bit-equal or nearly so (a length
# error of 1e-12 m moves a force by k_c / l * 1e-12 = 68400 / 1.4 * 1e-12 = 5e-8 N per step).
TOL_N = 1e-9


def test_closed_loop_forces_equal_the_python_controllers(planar_fmu: Path, tmp_path: Path) -> None:
    steps = 600
    python = _closed_loop(None, tmp_path / "py", steps)
    native = _closed_loop(planar_fmu, tmp_path / "c", steps)
    assert np.ptp(python, axis=0).max() > 0.5  # N: the motion moves the forces
    assert python.min() > ROBOT.f_min - 1.0 and python.max() < ROBOT.f_max + 5.0  # stable
    df = float(np.max(np.abs(native - python)))
    print(f"{ROBOT.name}: closed loop max |df| = {df:.3g} N over {steps} steps")
    assert df <= TOL_N
    off = _closed_loop(planar_fmu, tmp_path / "off", steps, **{"a[1,1]": ROBOT.a[0, 0] - 1e-4})
    assert float(np.max(np.abs(off - python))) > 1e3 * TOL_N  # the comparison can fail


@pytest.mark.parametrize(("index", "name"), [(3, "z"), (4, "a"), (5, "b")])
def test_a_locked_coordinate_is_refused_naming_the_input(
    planar_fmu: Path, tmp_path: Path, index: int, name: str
) -> None:
    # in Initialization Mode
    with open_slave(planar_fmu, tmp_path / "init") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.slave.enterInitializationMode()
        inst.set({f"x_des[{index}]": 0.01})
        with pytest.raises(FMICallException):
            inst.slave.exitInitializationMode()
        errors = inst.errors()
        assert len(errors) == 1 and f"input x_des[{index}] ({name}) = 0.01 must be 0" in errors[0]
    # in fmi2DoStep, after a good start
    with open_slave(planar_fmu, tmp_path / "step") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.slave.enterInitializationMode()
        inst.slave.exitInitializationMode()
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        inst.set({f"x_des[{index}]": -0.002, "x_des[1]": 0.1, "x_des[6]": 0.2})
        with pytest.raises(FMICallException):
            inst.slave.doStep(currentCommunicationPoint=DT, communicationStepSize=DT)
        errors = inst.errors()
        assert len(errors) == 1 and errors[0].startswith(
            f"fmi2DoStep: input x_des[{index}] ({name}) = -0.002 must be 0"
        )


def test_an_anchor_out_of_the_plane_is_refused(planar_fmu: Path, tmp_path: Path) -> None:
    with open_slave(planar_fmu, tmp_path / "u") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        inst.set({"b[2,3]": 0.01})
        inst.slave.enterInitializationMode()
        with pytest.raises(FMICallException):
            inst.slave.exitInitializationMode()
        errors = inst.errors()
        assert len(errors) == 1 and "a[2,3] and b[2,3] must be 0 m" in errors[0]


def _planar_robot_with_m(m: int):
    """KNTU with a fifth cable from the middle of the top edge to the platform's top (m = 5)
    and a sixth from the bottom edge to its bottom (m = 6); point anchors, as KNTU's."""
    extra_a = np.array([[0.0, 1.05, 0.0], [0.0, -1.05, 0.0]])[: m - 4]
    extra_b = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])[: m - 4]
    return ROBOT.with_(
        a=np.vstack([ROBOT.a, extra_a]),
        b=np.vstack([ROBOT.b, extra_b]),
        pulley_radius=np.zeros(m),
        swivel_axis=np.vstack([ROBOT.swivel_axis, ROBOT.swivel_axis[: m - 4]]),
    )


@pytest.mark.parametrize("m", [5, 6])
def test_core_for_planar_robots_with_more_cables(tmp_path: Path, m: int) -> None:
    """m - n = 2 (closed-form Procrustes) and m - n = 3 (Jacobi SVD) with FCN_N = 3."""
    robot = _planar_robot_with_m(m)
    assert (robot.m, robot.n) == (m, 3)
    core = CoreController(compile_core(m, tmp_path, n=3), robot)
    python = FcnController(robot)
    inputs = planar_inputs(500, robot)
    worst = dict.fromkeys(("l_cmd", "alpha", "beta", "p", "f_mean"), 0.0)
    saw_p = set()
    for k in range(inputs.steps):
        x, f = inputs.x_des[k], inputs.f[k]
        o = python.step(x, f, robot.f_ref)
        got = core.step(x, f, robot.f_ref)
        for key, a, b in zip(worst, got, (o.l_cmd, o.alpha, o.beta, o.p, o.f_mean), strict=True):
            worst[key] = max(worst[key], float(np.max(np.abs(np.asarray(a) - b))))
        saw_p.add(o.p == 1.0)
    print(f"planar core m = {m}: {worst}")
    assert saw_p == {True, False}, "the inputs must give p = 1 and p > 1"
    for key, value in worst.items():
        assert value <= TOLERANCES[key], f"{key} differs by {value:.3g}"
