"""The C controller against the Python reference fcn_fmu.algorithm.FcnController, open loop, on
the same input sequences: poses along a motion, forces that give p > 1 and p = 1.

* the FMU (through fmpy) for both kinematic models, the IK mode (enable_fcn false), the
  derivative filter T_f and communication steps of several sample times;
* the same run with FcnController.fmu and FcnControllerNative.fmu both in fmpy;
* fcn_core.c alone (ctypes) for m = 7 and m = 9, where Algorithm 1's Procrustes step is the
  1 x 1 closed form or the Jacobi SVD, and the Jacobi SVD against the 2 x 2 closed form.

Tolerances: l_cmd within 1e-12 m, alpha and beta within 1e-9 N (the nullspace basis, including
its orientation in the first cycle, is LAPACK's Householder one in both), p and f_mean within
1e-12. The measured differences are printed (pytest -s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fcn_core_binding import CoreController, compile_core
from fcn_native_harness import (
    TOLERANCES,
    assert_equivalent,
    motion_inputs,
    output_names,
    run_algorithm,
    run_controller_fmu,
)

from cdpr import ipanema_mini
from fcn_fmu.algorithm import FcnController


def _assert_covers_both_p_regimes(run: dict) -> None:
    assert np.any(run["p"] == 1.0) and np.any(run["p"] > 1.5), (
        "the inputs must give p = 1 and p > 1"
    )


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"kinematics": "point"},
        {"enable_fcn": False},
        {"T_f": 0.005, "K_d": 0.02},
    ],
    ids=["pulley", "point", "ik_mode", "derivative_filter"],
)
def test_fmu_matches_the_algorithm(native_fmu: Path, tmp_path: Path, settings: dict) -> None:
    inputs = motion_inputs(600, 1e-3)
    native = run_controller_fmu(native_fmu, inputs, tmp_path, parameters=settings)
    python = run_algorithm(inputs, **settings)
    _assert_covers_both_p_regimes(python)
    assert_equivalent(native, python, f"FMU vs algorithm {settings}")
    if settings.get("enable_fcn", True):
        assert np.max(np.abs(python["beta[1]"])) > 0.1, "the PID must be active"
    else:
        assert np.all(native["beta[1]"] == 0.0) and np.all(native["beta[2]"] == 0.0)
    # first cycle: no N_old yet, the basis is the deterministic QR one in both
    assert native["alpha[1]"][0] == pytest.approx(python["alpha[1]"][0], abs=1e-12)
    assert native["alpha[2]"][0] == pytest.approx(python["alpha[2]"][0], abs=1e-12)


def test_initialization_outputs_the_ik_lengths(native_fmu: Path, tmp_path: Path) -> None:
    """After fmi2ExitInitializationMode, before any step: l_cmd = IK(x_des), f_mean (Eq. 20)
    and p (Eq. 12) of the inputs; alpha, beta and their norms 0 (no cycle has run)."""
    from cdpr import inverse_kinematics

    inputs = motion_inputs(3, 1e-3)
    inputs.f[0, 0] = 31.0  # N, above f_max = 25: p > 1
    native = run_controller_fmu(native_fmu, inputs, tmp_path)
    first = run_algorithm(inputs)  # its row 0 is the first cycle on the inputs of row 0
    init = dict(zip(output_names(8, 2), native["init"], strict=True))
    kin = inverse_kinematics(ipanema_mini(), inputs.x_des[0], "pulley")
    assert np.abs(native["init"][:8] - kin.l).max() <= 1e-12
    assert init["f_mean"] == pytest.approx(np.mean(inputs.f[0]), abs=1e-12)
    assert init["p"] == first["p"][0] > 1.0  # Eq. 12 of the same f: the same operations
    rest = ("alpha[1]", "alpha[2]", "beta[1]", "beta[2]", "alpha_norm", "beta_norm")
    assert all(init[name] == 0.0 for name in rest)


def test_steps_of_several_sample_times(native_fmu: Path, tmp_path: Path) -> None:
    """fmi2DoStep(h = 3 T) runs three cycles on the inputs set at t."""
    inputs = motion_inputs(200, 3e-3)
    native = run_controller_fmu(native_fmu, inputs, tmp_path, step_size=3e-3)
    python = run_algorithm(inputs, cycles_per_step=3)
    assert_equivalent(native, python, "h = 3 T")


@pytest.mark.parametrize(
    "settings", [{}, {"kinematics": "point", "enable_fcn": False}], ids=["fcn", "ik_point"]
)
def test_both_fmus_in_fmpy(
    native_fmu: Path, python_fmu: Path, tmp_path: Path, settings: dict
) -> None:
    """FcnController.fmu and FcnControllerNative.fmu in the same host on the same inputs."""
    inputs = motion_inputs(300, 1e-3)
    python = run_controller_fmu(python_fmu, inputs, tmp_path / "py", parameters=settings)
    native = run_controller_fmu(native_fmu, inputs, tmp_path / "c", parameters=settings)
    _assert_covers_both_p_regimes(python)
    assert_equivalent(native, python, f"FcnControllerNative.fmu vs FcnController.fmu {settings}")
    assert np.abs(native["init"] - python["init"]).max() <= 1e-12


def _robot_with_m(m: int):
    """The IPAnema Mini with its last cable dropped (m = 7) or a ninth cable added (m = 9)."""
    robot = ipanema_mini()
    if m == 7:
        keep = slice(0, 7)
        return robot.with_(
            a=robot.a[keep].copy(),
            b=robot.b[keep].copy(),
            pulley_radius=robot.pulley_radius[keep].copy(),
            swivel_axis=robot.swivel_axis[keep].copy(),
        )
    # an upper cable from above the middle of the long side to the middle of the platform top
    return robot.with_(
        a=np.vstack([robot.a, [0.0, 0.3775, 0.447]]),
        b=np.vstack([robot.b, [0.0, 0.04, -0.0825]]),
        pulley_radius=np.append(robot.pulley_radius, 0.01),
        swivel_axis=np.vstack([robot.swivel_axis, [0.0, 0.0, -1.0]]),
    )


def _core_run(lib, robot, steps: int, **settings) -> dict[str, float]:
    python = FcnController(robot, **settings)
    core = CoreController(lib, robot, **settings)
    inputs = motion_inputs(steps, 1e-3, robot.m)
    worst = dict.fromkeys(("l_cmd", "alpha", "beta", "p", "f_mean"), 0.0)
    saw_p = set()
    for k in range(steps):
        x, f, f_ref = inputs.x_des[k], inputs.f[k], float(inputs.f_ref[k])
        o = python.step(x, f, f_ref)
        l_cmd, alpha, beta, p, f_mean = core.step(x, f, f_ref)
        for key, a, b in (
            ("l_cmd", l_cmd, o.l_cmd),
            ("alpha", alpha, o.alpha),
            ("beta", beta, o.beta),
            ("p", p, o.p),
            ("f_mean", f_mean, o.f_mean),
        ):
            worst[key] = max(worst[key], float(np.max(np.abs(np.asarray(a) - b))))
        saw_p.add(o.p == 1.0)
    assert saw_p == {True, False}, "the inputs must give p = 1 and p > 1"
    return worst


@pytest.mark.parametrize("m", [7, 9])
@pytest.mark.parametrize("kinematics", ["pulley", "point"])
def test_core_for_other_m(tmp_path: Path, m: int, kinematics: str) -> None:
    """m - n = 1 (sign of the 1 x 1 N~^T N_old) and m - n = 3 (Jacobi SVD) against the Python
    reference (np.linalg.svd for k > 2)."""
    robot = _robot_with_m(m)
    worst = _core_run(compile_core(m, tmp_path), robot, 600, kinematics=kinematics)
    print(f"core m = {m}, {kinematics}: {worst}")
    for key, value in worst.items():
        assert value <= TOLERANCES[key], f"{key} differs by {value:.3g}"


def test_jacobi_procrustes_equals_the_closed_form(tmp_path: Path) -> None:
    """The general Procrustes step (Jacobi SVD, compiled in with FCN_PROCRUSTES_JACOBI) gives
    the 2 x 2 closed form's results for the IPAnema Mini."""
    robot = ipanema_mini()
    worst = _core_run(compile_core(8, tmp_path, jacobi=True), robot, 600)
    print(f"core m = 8 with the Jacobi SVD: {worst}")
    for key, value in worst.items():
        assert value <= TOLERANCES[key], f"{key} differs by {value:.3g}"
