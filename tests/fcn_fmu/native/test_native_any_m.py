"""FcnControllerNative.fmu for any m > n = 6 (issue 20, item 2, the native FMU): built for the
test robots with 7 and 12 cables (robots/*.toml).

* the interface is sized from the robot (f[1..m], l_cmd[1..m], alpha/beta[1..m-n], the robot's
  a, b, pulley_radius, swivel_axis), the C code's FCN_M is m, fmpy validates it, and the
  modelDescription records the robot (name and SHA-256 of the file) in its description and in
  ``VendorAnnotations/Tool[@name="cdpr-fcn"]/Robot``;
* open loop, it gives fcn_fmu.algorithm.FcnController's outputs for that robot (the open-loop
  tolerances of test_native_equivalence);
* closed loop with the project's plant (plant_fmu.model.CdprPlant, driven directly), its cable
  forces are the Python controller's, and a 0.1 % change of one pulley radius shows the
  comparison can fail;
* ``robot_file`` stays empty: a robot file set at run time is refused with one line naming m.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fcn_native_harness import (
    TEST_ROBOTS,
    assert_equivalent,
    closed_loop_forces,
    motion_inputs,
    open_slave,
    run_algorithm,
    run_controller_fmu,
)
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from cdpr import IPANEMA_MINI_FILE
from cdpr.forces import home_pretension
from cdpr.robot import load_robot
from fcn_fmu.native.interface import built_for
from fcn_fmu.native.package import validate

KEYS = list(TEST_ROBOTS)


@pytest.mark.parametrize("key", KEYS)
def test_interface_is_sized_from_the_robot(robot_fmus: dict[str, Path], key: str) -> None:
    robot_file = TEST_ROBOTS[key]
    robot = load_robot(robot_file)
    m, k = robot.m, robot.m - robot.n
    fmu = robot_fmus[key]
    assert validate(fmu) == []
    md = read_model_description(str(fmu))
    names = [v.name for v in md.modelVariables]

    def count(base: str) -> int:
        return sum(1 for n in names if n.startswith(base + "["))

    assert (count("f"), count("l_cmd"), count("alpha"), count("beta")) == (m, m, k, k)
    assert (count("a"), count("b"), count("pulley_radius")) == (3 * m, 3 * m, m)
    assert [v.valueReference for v in md.modelVariables] == list(range(len(names)))
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["f_ref"]) == robot.f_ref
    # the forces start as the plant's at home (the IK pretension, as written by pythonfmu)
    assert float(start[f"f[{m}]"]) == float(f"{home_pretension(robot)[m - 1]:.16g}")
    assert float(start[f"a[{m},3]"]) == robot.a[m - 1, 2]
    config = zipfile.ZipFile(fmu).read("sources/config.h").decode()
    assert f"#define FCN_M {m}\n" in config
    sha256 = hashlib.sha256(robot_file.read_bytes()).hexdigest()
    record = built_for(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert record == {"robot_name": robot.name, "robot_sha256": sha256, "m": str(m), "n": "6"}
    assert robot.name in md.description and sha256 in md.description


def test_the_mini_build_records_the_mini(native_fmu: Path) -> None:
    record = built_for(zipfile.ZipFile(native_fmu).read("modelDescription.xml"))
    assert record["robot_name"] == "IPAnema Mini" and record["m"] == "8"
    assert record["robot_sha256"] == hashlib.sha256(IPANEMA_MINI_FILE.read_bytes()).hexdigest()


@pytest.mark.parametrize("key", KEYS)
def test_open_loop_matches_the_algorithm(
    robot_fmus: dict[str, Path], tmp_path: Path, key: str
) -> None:
    robot = load_robot(TEST_ROBOTS[key])
    inputs = motion_inputs(400, 1e-3, robot.m, f_ref=robot.f_ref)
    native = run_controller_fmu(robot_fmus[key], inputs, tmp_path)
    python = run_algorithm(inputs, robot=robot)
    assert np.any(python["p"] == 1.0) and np.any(python["p"] > 1.5)  # both regimes of Eq. 12
    assert np.max(np.abs(python["beta[1]"])) > 0.1  # the PID is active
    assert_equivalent(native, python, f"{robot.name}: FMU vs algorithm")


def _closed_loop(robot_file: Path, fmu: Path | None, unzip: Path, steps: int, **params: float):
    """The controller (the FMU in fmpy, or the Python algorithm for None) and CdprPlant in a
    1 ms loop along a small motion about home; the plant's measured forces, (steps, m)."""
    from plant_fmu.model import CdprPlant

    robot = load_robot(robot_file)
    dt = robot.cycle_time
    plant = CdprPlant(robot)
    t = np.arange(steps) * dt
    x = np.zeros((steps, 6))
    x[:, 0] = 0.02 * np.sin(2 * np.pi * t)
    x[:, 2] = 0.01 * np.sin(4 * np.pi * t)
    x[:, 5] = 0.05 * np.sin(2 * np.pi * t)
    T_f = _start("T_f", robot_file)
    return closed_loop_forces(robot, plant, x, fmu, unzip, params, T_f)


def _start(name: str, robot_file: Path) -> float:
    """The start value of ``name`` in the native interface for the robot (T_f: the slave's)."""
    from fcn_fmu.native.interface import native_interface

    return float(next(v.start for v in native_interface(load_robot(robot_file)) if v.name == name))


# Closed loop: both controllers do the same operations on the same numbers (open loop l_cmd
# agrees to 1e-12 m, measured bit-identical on the Mini's closed loop, issue 14); 1e-9 N is
# issue 14's bound. A length error of 1e-12 m would move a force by k_c / l * 1e-12 = 28500 /
# 0.5 * 1e-12 = 6e-8 N at most per step, so the bound holds only if the loops are bit-equal or
# nearly so, which is what the comparison is to show.
TOL_N = 1e-9


@pytest.mark.parametrize("key", KEYS)
def test_closed_loop_forces_equal_the_python_controllers(
    robot_fmus: dict[str, Path], tmp_path: Path, key: str
) -> None:
    robot_file = TEST_ROBOTS[key]
    robot = load_robot(robot_file)
    steps = 600
    python = _closed_loop(robot_file, None, tmp_path / "py", steps)
    native = _closed_loop(robot_file, robot_fmus[key], tmp_path / "c", steps)
    assert np.ptp(python, axis=0).max() > 0.1  # N: the motion moves the forces
    assert python.min() > robot.f_min - 1.0 and python.max() < robot.f_max + 5.0  # stable
    df = float(np.max(np.abs(native - python)))
    print(f"{robot.name}: closed loop max |df| = {df:.3g} N over {steps} steps")
    assert df <= TOL_N
    r1 = float(robot.pulley_radius[0])
    off = _closed_loop(
        robot_file, robot_fmus[key], tmp_path / "off", steps, **{"pulley_radius[1]": r1 * 1.001}
    )
    assert float(np.max(np.abs(off - python))) > 1e3 * TOL_N  # the comparison can fail


@pytest.mark.parametrize("key", KEYS)
def test_a_robot_file_at_run_time_is_refused(
    robot_fmus: dict[str, Path], tmp_path: Path, key: str
) -> None:
    m = load_robot(TEST_ROBOTS[key]).m
    with open_slave(robot_fmus[key], tmp_path / "u") as inst:
        inst.slave.setupExperiment(startTime=0.0)
        with pytest.raises(FMICallException):
            inst.set({"robot_file": str(IPANEMA_MINI_FILE)})
        errors = inst.errors()
        assert len(errors) == 1 and "\n" not in errors[0]
        assert "robot_file must be empty" in errors[0] and f"m = {m}" in errors[0]
