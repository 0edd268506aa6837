"""FcnControllerNative.fmu computes its outputs in Initialization Mode (issue 21, item 1).

* After fmi2EnterInitializationMode, fmi2GetReal of an output gives the value of the
  parameters and inputs set so far (l_cmd = the IK lengths of x_des, p of Eq. 12, f_mean of
  Eq. 20, fcn_gain of Algorithm 2; alpha, beta and their norms 0: no cycle has run, as in
  FcnController.fmu), and an input set in Initialization Mode moves the outputs that depend
  on it. fmi2ExitInitializationMode keeps them; in step mode only fmi2DoStep moves an output
  (Outputs: no direct feedthrough).
* ``ModelStructure/InitialUnknowns`` lists the true dependencies, checked against the
  behaviour: every input and parameter is moved in Initialization Mode, one at a time; an
  output that changes when a variable it does not list moves fails the test. Equality is
  exact: an output that does not depend on a variable is computed from the same numbers by the
  same operations, so it is bit-identical, and any real dependence shows in the last bits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fcn_native_harness import Opened, input_names, motion_inputs, open_slave, output_names
from fmpy import read_model_description

from cdpr import inverse_kinematics, ipanema_mini
from cdpr.forces import home_pretension
from cdpr.robot import load_robot
from fcn_fmu.algorithm import FcnController


def _initializing(inst: Opened) -> None:
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()


def _outputs(md) -> list[str]:
    return [v.name for v in md.modelVariables if v.causality == "output"]


def _values(inst: Opened, names: list[str]) -> list[float]:
    """The values of variables of any type but String, each read with its getter (in order)."""
    getters = {"Real": inst.slave.getReal, "Integer": inst.slave.getInteger}
    getters["Boolean"] = inst.slave.getBoolean
    return [float(getters[inst.types[n]]([inst.vr[n]])[0]) for n in names]


# how a non-Real known is moved in Initialization Mode (and set back)
_MOVES = {
    "kinematics": ("point", "pulley"),
    "enable_fcn": (False, True),
    "on_fault": ("hold", "fallback"),
    "f_valid": (False, True),
    "n_frozen": (21, 20),
    "n_lost": (4, 3),
}


def test_outputs_follow_what_is_set_in_initialization_mode(
    native_fmu: Path, tmp_path: Path
) -> None:
    robot = ipanema_mini()
    m, k = robot.m, robot.m - robot.n
    names = output_names(m, k)
    inputs = motion_inputs(40, 1e-3)
    with open_slave(native_fmu, tmp_path / "u") as inst:
        _initializing(inst)
        start = dict(zip(names, inst.real(names), strict=True))
        # start values: x_des = home = 0, f = the IK pretension at home: l = IK(0), p = 1 (f
        # within its limits), f_mean its mean, alpha = 0 (no cycle yet)
        home = inverse_kinematics(robot, np.zeros(6), "pulley").l
        assert np.abs(np.array([start[f"l_cmd[{i}]"] for i in range(1, m + 1)]) - home).max() <= (
            1e-12  # m: the C and Python IK agree to rounding (test_native_equivalence)
        )
        f_home = np.array([float(f"{v:.16g}") for v in home_pretension(robot)])
        assert start["p"] == 1.0 and start["alpha_norm"] == 0.0
        # a mean of m values near 17.5 N: C's and numpy's summation orders differ by ~m eps f
        assert abs(start["f_mean"] - f_home.mean()) <= 8 * m * np.finfo(float).eps * robot.f_max

        x = inputs.x_des[37]  # a pose off home
        f = inputs.f[37].copy()
        f[2] = robot.f_max + 4.0  # N: p > 1
        inst.slave.setReal([inst.vr[n] for n in input_names(m)], [*x, *f, robot.f_ref])
        now = dict(zip(names, inst.real(names), strict=True))
        first = FcnController(robot, f_ref=robot.f_ref).step(x, f, robot.f_ref)
        l_now = np.array([now[f"l_cmd[{i}]"] for i in range(1, m + 1)])
        assert np.abs(l_now - inverse_kinematics(robot, x, "pulley").l).max() <= 1e-12
        assert np.abs(l_now - home).max() > 1e-3  # m: the pose moved the lengths
        assert now["p"] == pytest.approx(first.p, abs=1e-12) and now["p"] > 1.0
        assert now["f_mean"] == pytest.approx(np.mean(f), abs=1e-12)
        rest = [f"{v}[{i}]" for v in ("alpha", "beta") for i in range(1, k + 1)]
        assert all(now[n] == 0.0 for n in [*rest, "alpha_norm", "beta_norm"])

        inst.set({"kinematics": "point"})  # a parameter set in Initialization Mode counts too
        point = np.array(inst.real([f"l_cmd[{i}]" for i in range(1, m + 1)]))
        assert np.abs(point - inverse_kinematics(robot, x, "point").l).max() <= 1e-12

        inst.slave.exitInitializationMode()
        after = inst.real(names)
        assert np.array_equal(after[:m], point)  # exit keeps them
        inst.slave.setReal([inst.vr[n] for n in input_names(m)], inputs.row(0))
        assert inst.real(names) == after  # step mode: only fmi2DoStep moves the outputs
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        assert inst.real(names) != after


def test_an_impossible_pose_in_initialization_mode_is_an_error(
    native_fmu: Path, tmp_path: Path
) -> None:
    """Outputs that cannot be computed are not made up: fmi2GetReal returns fmi2Error naming
    the cable (a pose on a pulley's swivel axis)."""
    from fmpy.fmi1 import FMICallException

    robot = ipanema_mini()
    with open_slave(native_fmu, tmp_path / "u") as inst:
        _initializing(inst)
        x = [*(robot.a[4, :2] - robot.b[4, :2]), 0.0, 0.0, 0.0, 0.0]
        inst.slave.setReal([inst.vr[f"x_des[{i}]"] for i in range(1, 7)], x)
        assert inst.real(["f_ref"]) == [robot.f_ref]  # a non-output is read without computing
        with pytest.raises(FMICallException):
            inst.real(["l_cmd[1]"])
        assert any("swivel axis" in e and "Initialization Mode" in e for e in inst.errors())


def _perturbed(value: float) -> float:
    """A small move of a start value (relative 1e-4, or 1e-4 for a zero)."""
    return value + 1e-4 * max(abs(value), 1.0)


def _check_dependencies(fmu: Path, unzip: Path, robot_file: Path | None) -> None:
    robot = load_robot(robot_file)
    md = read_model_description(str(fmu))
    outputs = _outputs(md)
    listed = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert sorted(listed) == sorted(outputs)  # every output is an initial unknown
    knowns = {v.name: v for v in md.modelVariables if v.causality in ("input", "parameter")}
    assert all(set(deps) <= set(knowns) for deps in listed.values())
    assert all(not u.dependencies for u in md.outputs)  # no direct feedthrough
    m = robot.m
    inputs = motion_inputs(40, 1e-3, m, f_ref=robot.f_ref)
    with open_slave(fmu, unzip) as inst:
        _initializing(inst)
        # a pose off home, one force above f_max (p > 1, so p depends on f_max and p_scale)
        f = inputs.f[37].copy()
        f[0] = robot.f_max + 4.0
        inst.slave.setReal(
            [inst.vr[n] for n in input_names(m)], [*inputs.x_des[37], *f, robot.f_ref]
        )
        base = _values(inst, outputs)
        moved_by: dict[str, set[str]] = {name: set() for name in outputs}
        for name, var in knowns.items():
            if var.type == "Real":
                value = inst.real([name])[0]
                inst.set({name: _perturbed(value)})
                now = _values(inst, outputs)
                inst.set({name: value})
            elif name in _MOVES:
                inst.set({name: _MOVES[name][0]})
                now = _values(inst, outputs)
                inst.set({name: _MOVES[name][1]})
            else:  # robot_file: must stay empty (test_native_fmi); _error_code is no known
                continue
            assert _values(inst, outputs) == base  # restored
            for out, a, b in zip(outputs, base, now, strict=True):
                if a != b:
                    moved_by[out].add(name)
        assert not inst.errors()
    for out in outputs:
        unlisted = moved_by[out] - listed[out]
        assert not unlisted, f"{out} moves with {sorted(unlisted)}, not in its dependencies"
    # the listing is not vacuous: every output but the resting cycle's moves with what it lists
    for out in outputs:
        if out.startswith(("alpha", "beta", "fault", "limited")):  # nothing seen, no cycle
            assert listed[out] == set() and moved_by[out] == set(), out
        else:
            assert moved_by[out], f"{out} moved with nothing"
    for i in range(1, m + 1):  # cable i's length follows its own anchors and the pose only
        own = {f"a[{i},1]", f"b[{i},2]", "x_des[1]", "x_des[6]", f"pulley_radius[{i}]"}
        assert own <= moved_by[f"l_cmd[{i}]"]
        j = i % m + 1
        assert f"a[{j},1]" not in listed[f"l_cmd[{i}]"]
    assert {"f_max", "p_scale", "f[1]"} <= moved_by["p"]
    assert moved_by["f_mean"] == {f"f[{i}]" for i in range(1, m + 1)}
    assert moved_by["fcn_active"] == listed["fcn_active"] == {"enable_fcn"}
    # the gain of Algorithm 2 (issue 24): of f, f_ref, p_scale and the nullspace of the pose,
    # which every cable's geometry and the kinematic model move
    gain_moves = {"f[1]", "f[2]", "f_ref", "f_max", "p_scale", "x_des[1]", "kinematics"}
    assert gain_moves | {"a[2,1]", "b[3,2]", f"pulley_radius[{m}]"} <= moved_by["fcn_gain"]


def test_initial_unknowns_are_the_true_dependencies(native_fmu: Path, tmp_path: Path) -> None:
    _check_dependencies(native_fmu, tmp_path / "u", None)


def test_initial_unknowns_of_a_seven_cable_build(
    robot_fmus: dict[str, Path], tmp_path: Path
) -> None:
    from fcn_native_harness import TEST_ROBOTS

    _check_dependencies(robot_fmus["seven"], tmp_path / "u", TEST_ROBOTS["seven"])
