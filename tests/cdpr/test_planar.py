"""Planar robots (n = 3: x, y, rotation about z), embedded as spatial ones with z and the tilts
locked: structure matrix, kinematics, workspace and check against planar formulas."""

import math

import numpy as np
import pytest

from cdpr import inverse_kinematics, shipped_robot
from cdpr.check import check_robot
from cdpr.workspace import feasible, line_search, workspace_volume

ROBOT = shipped_robot("kntu_planar")


def _planar_AT(robot, x, y, theta):
    """A^T (3, m) from 2-D formulas alone: u_i = (a_i - p - R b_i) / l_i, moment (R b_i) x u_i."""
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    Rb = robot.b[:, :2] @ R.T
    d = robot.a[:, :2] - np.array([x, y]) - Rb
    l = np.linalg.norm(d, axis=1)
    u = d / l[:, None]
    return np.vstack([u.T, Rb[:, 0] * u[:, 1] - Rb[:, 1] * u[:, 0]]), l


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.3, -0.2, 0.4), (-0.5, 0.6, -1.0)])
def test_structure_matrix_rows_are_the_planar_ones(pose):
    kin = inverse_kinematics(ROBOT, ROBOT.spatial_pose(np.array(pose)), "pulley")
    AT, l = _planar_AT(ROBOT, *pose)
    # both are a few flops of O(1) numbers: agreement to a few eps
    np.testing.assert_allclose(ROBOT.dof_rows(kin.AT), AT, rtol=0, atol=1e-14)
    np.testing.assert_allclose(kin.l, l, rtol=0, atol=1e-14)
    # the locked rows hold what the plane takes: no z force, no tilting moment from in-plane
    # cables (all anchors in z = 0)
    np.testing.assert_allclose(kin.AT[[2, 3, 4]], 0.0, atol=1e-15)


def test_lengths_change_as_minus_A():
    x = np.array([0.2, 0.1, 0.3])
    AT = ROBOT.dof_rows(inverse_kinematics(ROBOT, ROBOT.spatial_pose(x), "pulley").AT)
    h = 1e-6
    J = np.empty((ROBOT.m, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        lp = inverse_kinematics(ROBOT, ROBOT.spatial_pose(x + e), "pulley").l
        lm = inverse_kinematics(ROBOT, ROBOT.spatial_pose(x - e), "pulley").l
        J[:, k] = (lp - lm) / (2 * h)
    # central differences: error ~ h^2 l''' (l''' ~ 1/l^2 ~ 1 here) plus rounding eps l / h
    np.testing.assert_allclose(J, -AT.T, rtol=0, atol=1e-8)


def test_workspace_is_symmetric_like_the_frame():
    # KNTU's anchors are symmetric under x -> -x and y -> -y, so is its workspace
    assert feasible(ROBOT, [0.0, 0.0, 0.0]) and not feasible(ROBOT, [1.0, 0.95])
    tol = 1e-4  # line_search's bracket: the border within tol / 2 of the value
    for target in ([1.0, 0.0], [0.0, 1.0], [0.7, 0.7]):
        d_plus = line_search(ROBOT, target, origin=[0.0, 0.0], tol=tol)
        d_minus = line_search(ROBOT, [-v for v in target], origin=[0.0, 0.0], tol=tol)
        assert d_plus is not None and abs(d_plus - d_minus) <= tol
    vol = workspace_volume(ROBOT, resolution=0.1)
    pts = {tuple(np.round(p[:2], 6)) for p in vol.points}
    assert pts == {(-x + 0.0, y) for x, y in pts} == {(x, -y + 0.0) for x, y in pts}
    frame_area = float(np.ptp(ROBOT.a[:, 0]) * np.ptp(ROBOT.a[:, 1]))
    assert 0.0 < vol.grid_volume < frame_area and np.all(vol.points[:, 2] == 0.0)
    assert vol.grid_volume == pytest.approx(len(vol.points) * 0.1**2, rel=1e-12)


def test_rotation_leaves_the_workspace():
    # turning the platform by 90 deg crosses cables 1/2 and 3/4: beyond the border
    assert feasible(ROBOT, [0.0, 0.0, 0.2])
    assert not feasible(ROBOT, [0.0, 0.0, math.pi / 2])


def test_check_planar_singular():
    # all platform anchors in one point: no moment about z (rank 2 of 3)
    check = check_robot(ROBOT.with_(b=np.zeros((4, 3))))
    (error,) = [p for p in check.problems if p.error and "singular" in p.message]
    assert error.field == "home.pose" and "rank 2 of 3" in error.message


def test_check_planar_home():
    check = check_robot(ROBOT)
    assert check.ok and (check.m, check.n, check.nullspace_dim) == (4, 3, 1)
    # no weight in the plane and a symmetric frame: every cable at f_ref
    np.testing.assert_allclose(check.f_ik, ROBOT.f_ref, rtol=1e-14)
