"""The local gain of Algorithm 2 (fcn_fmu.algorithm.algorithm_gain) and the gain-normalized
FCN (gain_normalization): against finite differences, the issue's reference table, and the
PID's input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdpr import inverse_kinematics, ipanema_mini, load_robot
from cdpr.forces import P_SCALE_PAPER
from fcn_fmu.algorithm import FcnController, algorithm_gain, force_correction, nullspace
from fcn_fmu.supervisor import SupervisorParams

MINI = ipanema_mini()
DATA = Path(__file__).resolve().parents[2] / "cdpr" / "data"


def _central_difference_gain(robot, f, N, h=1e-6):
    def alpha(b):
        return force_correction(f + N @ b, N, robot.f_ref, robot.f_min, robot.f_max, P_SCALE_PAPER)[
            0
        ]

    k = N.shape[1]
    J = np.column_stack([(alpha(h * e) - alpha(-h * e)) / (2 * h) for e in np.eye(k)])
    return float(np.linalg.svd(J, compute_uv=False)[0])


@pytest.mark.parametrize("robot_file", [None, "spatial12.toml", "kntu_planar.toml"])
@pytest.mark.parametrize("seed", range(4))
def test_gain_is_the_derivative_of_algorithm_2(robot_file, seed):
    """Beyond the limits (p > 1, one cable clearly the most violating: away from Eq. 12's
    kinks) the closed form equals central differences of force_correction. The difference
    error is O(h^2 |d3 alpha|) ~ 1e-9 relative here; 1e-6 leaves room for its rounding
    (eps / h ~ 1e-10 of alpha's scale)."""
    robot = MINI if robot_file is None else load_robot(DATA / robot_file)
    rng = np.random.default_rng(seed)
    pose = robot.spatial_pose(robot.home)
    AT = robot.dof_rows(inverse_kinematics(robot, pose).AT)
    N = nullspace(AT)
    span = robot.f_max - robot.f_min
    f = robot.f_ref + 0.3 * span * rng.standard_normal(robot.m)
    f[rng.integers(robot.m)] = robot.f_max + 0.5 * span  # the largest violation, unique
    kappa = algorithm_gain(f, N, robot.f_ref, robot.f_min, robot.f_max, P_SCALE_PAPER)
    assert kappa == pytest.approx(_central_difference_gain(robot, f, N), rel=1e-6)


def test_gain_is_one_within_the_limits():
    AT = inverse_kinematics(MINI, np.zeros(6)).AT
    f = np.linspace(11.0, 24.0, 8)
    assert algorithm_gain(f, nullspace(AT), 17.5, 10.0, 25.0) == 1.0


@pytest.mark.parametrize(
    ("point", "mass", "kappa"),
    [
        ("r0", 0.0, 1.00),
        ("r0", 2.916, 1.00),
        ("r1", 0.0, 4.62),
        ("r1", 2.916, 9.38),
        ("r2", 0.0, 1.00),
        ("r2", 2.916, 3.08),
    ],
)
def test_the_issues_table_at_fcns_stationary_state(point, mass, kappa):
    """Issue 24's table, computed there independently (Eqs. 10-13 transcribed anew, an SVD
    nullspace). At r2 two cables tie for the largest violation (the pose is symmetric): the
    shared gradient of Eq. 12 is what the independent central differences gave (3.08; either
    one-sided choice alone gives 3.21)."""
    from sims.experiments.gain_map import gain_at
    from sims.experiments.scenarios import robot_points

    got, _ = gain_at(MINI, robot_points(MINI)[point], mass)
    assert got == pytest.approx(kappa, abs=0.005)


def _run(gain_normalization: bool, f: np.ndarray, n: int = 3):
    ctrl = FcnController(
        MINI, gain_normalization=gain_normalization, supervisor=SupervisorParams.inactive()
    )
    x = np.array([0.18, 0.14, 0.10, 0.0, 0.0, 0.0])
    return [ctrl.step(x, f) for _ in range(n)]


def test_normalization_divides_the_pids_input_by_the_gain():
    f = np.array([12.0, 30.0, 15.0, 9.0, 20.0, 22.0, 11.0, 16.0])
    paper, norm = _run(False, f, 1), _run(True, f, 1)
    kappa = paper[0].fcn_gain
    assert kappa == norm[0].fcn_gain and kappa != 1.0
    # the first sample: beta = (K_p + K_i T) alpha_in, no derivative yet
    expected = paper[0].beta / max(1.0, kappa)
    np.testing.assert_allclose(norm[0].beta, expected, rtol=1e-12)
    np.testing.assert_array_equal(norm[0].alpha, paper[0].alpha)  # alpha itself unchanged


def test_normalization_changes_nothing_within_the_limits():
    f = np.linspace(11.0, 24.0, 8)
    for a, b in zip(_run(False, f), _run(True, f), strict=True):
        assert a.fcn_gain == 1.0
        np.testing.assert_array_equal(a.l_cmd, b.l_cmd)
        np.testing.assert_array_equal(a.beta, b.beta)
