"""The FCN controller (fcn_fmu.algorithm) for a planar robot (issue 20): the shipped 4-cable KNTU
robot, n = 3 (x, y, rotation c about z), embedded as spatial (pose [x, y, z, a, b, c] with
z = a = b = 0). Its structure matrix is the rows (0, 1, 5) of the spatial A^T (3 x m), the
nullspace m x (m - 3) = 4 x 1.

* Algorithm 1: the controller's N is orthonormal, in the kernel of the 3 x m structure matrix,
  spans all of it, and is continuous along a motion;
* one cycle is the public functions composed on the robot's rows of A^T (bit for bit), and the
  IPAnema Mini's cycle the same composition on all six rows (its path is unchanged);
* Algorithm 2 on the planar robot: Eq. 14 from Eqs. 9 to 13 written out, the correction leaves
  the platform wrench unchanged, one full p = 1 correction reaches the least-squares state, for
  p > 1 it descends phi (fcn_fmu.stationary), and FCN's stationary forces give alpha = 0;
* a desired pose with a locked coordinate other than 0 is refused, naming it;
* FcnController.fmu's slave is sized from the robot of the build (m = 4, k = 1).
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpr import RobotFileError, inverse_kinematics, ipanema_mini, shipped_robot
from cdpr.forces import P_SCALE_PAPER
from cdpr.robot import IPANEMA_MINI_FILE, ROBOT_FILES
from fcn_fmu.algorithm import (
    FcnController,
    Pid,
    continuous_nullspace,
    force_correction,
    length_offsets,
    locked_coordinates_error,
)
from fcn_fmu.stationary import stationary_forces
from fcn_fmu.supervisor import SupervisorParams

ROBOT = shipped_robot("kntu_planar")
EPS = float(np.finfo(float).eps)

# planar poses [x, y, c] (m, m, rad) inside KNTU's workspace (tests/cdpr/test_planar.py), with
# rotations, and the file's named points
POSES = [(0.0, 0.0, 0.0), (0.3, -0.2, 0.3), (-0.4, 0.25, -0.2), *map(tuple, ROBOT.points.values())]


def _x6(pose: tuple[float, float, float]) -> np.ndarray:
    return ROBOT.spatial_pose(np.asarray(pose, dtype=float))


def _structure_matrix(robot, x6: np.ndarray, kinematics: str = "pulley") -> np.ndarray:
    """The robot's n x m structure matrix at the spatial pose x6: its rows of Eq. 2's A^T."""
    return robot.dof_rows(inverse_kinematics(robot, x6, kinematics).AT)


def _planar_motion(steps: int, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """x_des (steps, 6) moving in x, y and c only (z = a = b = 0), up to 0.3 m and 0.3 rad
    from home; f (steps, m) about f_ref that stays inside [f_min, f_max] in the first half of
    every 0.2 s (p = 1) and leaves it in the second half (p > 1)."""
    t = np.arange(steps) * dt
    x = np.zeros((steps, 6))
    x[:, 0] = 0.3 * np.sin(2 * np.pi * 1.0 * t)
    x[:, 1] = 0.2 * np.sin(2 * np.pi * 0.7 * t)
    x[:, 5] = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    span = ROBOT.f_max - ROBOT.f_min
    swing = np.where((t % 0.2) < 0.1, 0.2 * span, 0.8 * span)
    f = ROBOT.f_ref + swing[:, None] * np.sin(2 * np.pi * 5.0 * t[:, None] + 0.7 * np.arange(4))
    return x, f


# --- Algorithm 1 ------------------------------------------------------------------------------


@pytest.mark.parametrize("pose", POSES)
def test_nullspace_is_orthonormal_and_the_kernel_of_the_3_x_m_structure_matrix(pose) -> None:
    x6 = _x6(pose)
    controller = FcnController(ROBOT)
    controller.step(x6, np.full(ROBOT.m, ROBOT.f_ref))
    N = controller.N
    AT = _structure_matrix(ROBOT, x6)
    m, n = ROBOT.m, ROBOT.n
    assert AT.shape == (3, 4) and N.shape == (m, m - n) == (4, 1)
    # Householder QR: Q is orthogonal to a few m eps and A^T Q_2 is m eps |A^T| (backward
    # stability, Golub & Van Loan 5.2.1); 4 m eps leaves a factor 4 for the constants.
    tol = 4 * m * EPS
    assert np.max(np.abs(N.T @ N - np.eye(m - n))) <= tol
    assert np.max(np.abs(AT @ N)) <= tol * max(1.0, float(np.linalg.norm(AT, 2)))
    # the kernel has dimension m - n (A^T has full rank 3) and N spans it: the SVD's kernel
    # vector lies in span(N) to within the angle between the computed subspaces, eps / sigma_min
    sigma = np.linalg.svd(AT, compute_uv=False)
    assert sigma[-1] > 1e-3 * sigma[0]  # well conditioned: the workspace interior
    v = np.linalg.svd(AT)[2][-1]
    assert abs(1.0 - np.linalg.norm(N.T @ v)) <= tol * sigma[0] / sigma[-1]


def test_the_spatial_a_t_of_the_planar_robot_has_zero_locked_rows() -> None:
    """The embedding the controller relies on: rows z, a, b of Eq. 2's A^T are zero (no force
    normal to the plane, no tilting moment), so the 3 x m rows are the whole structure matrix."""
    for pose in POSES:
        AT6 = inverse_kinematics(ROBOT, _x6(pose), "pulley").AT
        # u_z = (a_z - z - (R b)_z) / l with every term exactly 0; the moments' z-products too
        assert np.max(np.abs(AT6[[2, 3, 4]])) <= EPS


def test_nullspace_is_continuous_along_a_motion() -> None:
    """Algorithm 1: N^T N_old stays close to 1 (no sign flip of the 1-D basis), although the
    deterministic QR basis alone may flip."""
    x, f = _planar_motion(1000)
    controller = FcnController(ROBOT)
    previous = None
    for k in range(x.shape[0]):
        controller.step(x[k], f[k])
        N = controller.N
        if previous is not None:
            # 1 ms at <= 0.3 m/s and 0.3 rad/s moves a unit basis by well under 1e-2
            assert float(N[:, 0] @ previous[:, 0]) > 0.99
        previous = N


# --- the cycle is the composition of the public functions on the robot's rows -----------------


def _composed(robot, x: np.ndarray, f: np.ndarray, **gains: float) -> list[np.ndarray]:
    """l_cmd of every cycle from the public functions: IK, the robot's rows of A^T, Algorithm 1,
    Algorithm 2, PID, Eq. 19."""
    pid = Pid(robot.m - robot.n, robot.cycle_time, **gains)
    N, out = None, []
    for k in range(x.shape[0]):
        kin = inverse_kinematics(robot, x[k], "pulley")
        N = continuous_nullspace(robot.dof_rows(kin.AT), N)
        alpha, _, _ = force_correction(
            f[k], N, robot.f_ref, robot.f_min, robot.f_max, P_SCALE_PAPER
        )
        beta = pid.step(alpha)
        out.append(np.concatenate([kin.l + length_offsets(kin.l, N, beta, robot.k_c), alpha]))
    return out


@pytest.mark.parametrize("robot_name", ["kntu_planar", "ipanema_mini"])
def test_one_cycle_is_the_public_functions_on_the_robots_rows(robot_name: str) -> None:
    """The compiled cycle and the public wrappers run the same kernels on the same numbers, so
    they agree bit for bit: for the planar robot on its 3 rows of A^T, for the IPAnema Mini on
    all 6 (the spatial path of the cycle is the one it always was)."""
    robot = shipped_robot(robot_name)
    x, f = _planar_motion(300)
    if robot.n == 6:  # the Mini: a small spatial motion, forces on its own f_ref and limits
        x = x * np.array([0.2, 0.2, 0.0, 0.0, 0.0, 0.3]) + np.array([0, 0, 0.02, 0.03, -0.02, 0])
        f = robot.f_ref + (f[:, [0, 1, 2, 3, 0, 1, 2, 3]] - ROBOT.f_ref) * (
            (robot.f_max - robot.f_min) / (ROBOT.f_max - ROBOT.f_min)
        )
    gains = {"K_p": 0.206, "K_i": 14.3, "K_d": 0.0063}
    # the public functions have no fault supervisor: it is off here (its tests:
    # tests/fcn_fmu/test_supervisor.py)
    controller = FcnController(robot, **gains, supervisor=SupervisorParams.inactive())
    expected = _composed(robot, x, f, **gains)
    for k in range(x.shape[0]):
        o = controller.step(x[k], f[k])
        assert np.array_equal(np.concatenate([o.l_cmd, o.alpha]), expected[k]), k


# --- Algorithm 2 on the planar robot ------------------------------------------------------------


def _eq13(f: np.ndarray, p: float) -> np.ndarray:
    """Delta f of Eq. 13 written out: -(|f^| / |f^^p|) f^^p, f^ = f - f_ref (Eqs. 9, 11)."""
    f_hat = f - ROBOT.f_ref
    power = np.sign(f_hat) * np.abs(f_hat) ** p
    return -np.linalg.norm(f_hat) / np.linalg.norm(power) * power


@pytest.mark.parametrize("pose", POSES[:3])
@pytest.mark.parametrize("forces", [[30.0, 35.0, 28.0, 36.0], [2.0, 40.0, 64.0, 30.0]])
def test_algorithm_2_on_the_planar_robot(pose, forces) -> None:
    f = np.asarray(forces)
    AT = _structure_matrix(ROBOT, _x6(pose))
    N = continuous_nullspace(AT)
    alpha, delta_f, p = force_correction(f, N, ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER)
    violation = max(0.0, f.max() - ROBOT.f_max, ROBOT.f_min - f.min())
    assert p == 1.0 + P_SCALE_PAPER * violation  # Eq. 12 (one rounding, the same operations)
    assert alpha.shape == (1,)
    # Eq. 13 and Eq. 14: the kernel computes f^^p from f^ / max|f^| (overflow), which changes
    # the rounding only: a few eps relative per element, p of them compounded by the power
    scale = float(np.linalg.norm(f - ROBOT.f_ref))
    np.testing.assert_allclose(delta_f, _eq13(f, p), rtol=0.0, atol=4 * (p + 1) * EPS * scale)
    np.testing.assert_allclose(
        alpha, N.T @ delta_f, rtol=0.0, atol=4 * (p + 1) * ROBOT.m * EPS * scale
    )
    # the correction N alpha is a force change in the nullspace: the platform wrench stays
    wrench_change = AT @ (N @ alpha)
    assert np.max(np.abs(wrench_change)) <= 4 * ROBOT.m * EPS * np.abs(AT).max() * abs(alpha[0])
    f_hat = f - ROBOT.f_ref
    if p == 1.0:
        # one full correction reaches the equilibrium closest to f_ref 1, where alpha = 0: up
        # to the rounding of f + N alpha and of N^T Delta f (m eps max|f| each, |N| = 1)
        alpha2, _, p2 = force_correction(
            f + N @ alpha, N, ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER
        )
        assert p2 == 1.0 and abs(alpha2[0]) <= 4 * ROBOT.m * EPS * float(np.abs(f).max())
    else:
        # a descent direction of phi = sum |f^|^(p + 1) / (p + 1) (fcn_fmu.stationary), whose
        # gradient in the nullspace coordinates is N^T f^^p: the slope is -c |N^T f^^p|^2 < 0
        slope = float((np.sign(f_hat) * np.abs(f_hat) ** p) @ (N @ alpha))
        assert slope < 0.0


@pytest.mark.parametrize("load", [[0.0, 0.0, 0.0], [72.0, -30.0, 4.8]])
def test_alpha_vanishes_at_fcns_stationary_forces(load) -> None:
    """fcn_fmu.stationary on the 3 x m structure matrix: the forces balance an in-plane wrench
    (f_x, f_y N, m_z N m; the nonzero one pushes cables beyond their limits, p = 3.9), and at them
    Algorithm 2's alpha is 0 up to the solver's stopping rule."""
    AT = _structure_matrix(ROBOT, _x6(POSES[1]))
    g = np.asarray(load)
    s = stationary_forces(AT, g, ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER)
    scale = float(np.abs(s.f - ROBOT.f_ref).max())
    # equilibrium: lstsq and the products, a few m eps (|A^T| |f| + |g|)
    np.testing.assert_allclose(
        AT @ s.f, -g, rtol=0.0, atol=4 * ROBOT.m * EPS * (np.abs(AT).max() * s.f.sum() + 1.0)
    )
    N = continuous_nullspace(AT)
    alpha, _, p = force_correction(s.f, N, ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER)
    assert (p > 1.0) == bool(np.any(g))
    # Newton stops after a step <= GAMMA_RTOL (1e-12) * max|f^| in gamma; alpha moves with it
    # by at most p |N^T D N| |step| <= p times that (D = |x|^(p-1) <= 1, |N| = 1), and Brent's
    # p (<= P_XTOL + 4 eps p) adds as much again through ln|x| terms of order 1: 1e-10 * scale
    # is a bound with a factor of about 10 for p of a few.
    assert abs(alpha[0]) <= 1e-10 * max(p, 1.0) * scale


# --- the pose's locked coordinates ---------------------------------------------------------------


@pytest.mark.parametrize(("index", "name"), [(2, "z"), (3, "a"), (4, "b")])
def test_a_nonzero_locked_coordinate_is_refused_naming_it(index: int, name: str) -> None:
    controller = FcnController(ROBOT)
    x = _x6((0.1, 0.1, 0.1))
    x[index] = 1e-3
    with pytest.raises(ValueError, match=rf"x_des\[{index + 1}\] \({name}\) = 0\.001 must be 0"):
        controller.step(x, np.full(ROBOT.m, ROBOT.f_ref))
    x[index] = np.nan
    assert locked_coordinates_error(ROBOT, x) is not None
    # -0.0 is 0; the robot's own coordinates take any value; a spatial robot locks nothing
    x[index] = -0.0
    assert locked_coordinates_error(ROBOT, x) is None
    controller.step(x, np.full(ROBOT.m, ROBOT.f_ref))
    assert locked_coordinates_error(ipanema_mini(), np.full(6, 0.01)) is None


# --- FcnController.fmu's slave, sized from the robot of the build -------------------------------


@pytest.fixture
def planar_slave(monkeypatch: pytest.MonkeyPatch):
    """fcn_fmu.slave.FcnController as the build instantiates it for the planar robot (the robot
    of the build named by CDPR_FCN_BUILD_ROBOT, fmu_common.built_robot)."""
    from fcn_fmu.slave import FcnController as Slave
    from fmu_common import BUILD_ROBOT_ENV

    monkeypatch.setenv(BUILD_ROBOT_ENV, str(ROBOT_FILES["kntu_planar"]))
    return Slave(instance_name="planar")


def test_the_slave_is_sized_from_the_robot_of_the_build(planar_slave) -> None:
    s = planar_slave
    assert (len(s.x_des), len(s.f), len(s.l_cmd), len(s.alpha), len(s.beta)) == (6, 4, 4, 1, 1)
    assert s.f_max == ROBOT.f_max and s.k_c == ROBOT.k_c and s.f_ref == ROBOT.f_ref
    s.x_des[:] = _x6((0.2, -0.1, 0.2))
    s.initialize(0.0)
    np.testing.assert_array_equal(s.l_cmd, inverse_kinematics(ROBOT, s.x_des, "pulley").l)
    s.step(0.0, ROBOT.cycle_time)
    o = FcnController(ROBOT, T_f=s.T_f).step(s.x_des, s.f, s.f_ref)
    assert np.array_equal(s.l_cmd, o.l_cmd) and np.array_equal(s.beta, o.beta)


def test_the_slave_refuses_a_locked_coordinate_and_another_robot(planar_slave) -> None:
    s = planar_slave
    s.x_des[4] = 0.02
    with pytest.raises(ValueError, match=r"input x_des\[5\] \(b\) = 0\.02 must be 0"):
        s.initialize(0.0)
    s.x_des[4] = 0.0
    s.robot_file = str(IPANEMA_MINI_FILE)
    with pytest.raises(RobotFileError, match="m = 8 cables; this interface is built for m = 4"):
        s.initialize(0.0)
