"""Robot check (cdpr.check): the figures at home, and each error naming what is wrong."""

import numpy as np
import pytest

from cdpr import ROBOT_FILES, Robot, inverse_kinematics, ipanema_mini, shipped_robot
from cdpr.check import SINGULAR_COND, check_robot, reference_distribution

MINI = ipanema_mini()
JSON_KEYS = {"m", "n", "nullspace_dim", "home", "lengths", "wrench_feasible", "f_ik", "f_fcn"}


def _errors(check) -> dict[str, str]:
    return {p.field: p.message for p in check.problems if p.error}


def test_mini_at_home():
    check = check_robot(MINI)
    assert check.ok and check.problems == []
    assert (check.m, check.n, check.nullspace_dim) == (8, 6, 2)
    assert check.wrench_feasible and check.margin > 0
    kin = inverse_kinematics(MINI, np.zeros(6), "pulley")
    np.testing.assert_array_equal(check.lengths, kin.l)
    assert check.f_fcn is None  # no stationary function given
    d = check.to_dict()
    assert JSON_KEYS | {"problems"} <= set(d) and d["problems"] == []


def test_ik_pretension_is_the_plants_calibration():
    # the pretension reported is the one CdprPlant calibrates its drives to at home
    from plant_fmu.statics import calibration

    f_cal = calibration(MINI).f_cal
    f_ik = check_robot(MINI).f_ik
    # both are the same formula of the same A^T: equal to the rounding of a pinv solve
    np.testing.assert_allclose(f_ik, f_cal, rtol=0, atol=1e-12 * MINI.f_max)


def test_ik_pretension_is_nearest_to_f_ref():
    kin = inverse_kinematics(MINI, np.zeros(6), "pulley")
    g = MINI.gravity_wrench(np.eye(3))
    f = reference_distribution(kin.AT, g, MINI.f_ref)
    # Eq. 3 holds, and f - f_ref 1 has no nullspace component (the 2-norm minimizer)
    _, s, vt = np.linalg.svd(kin.AT)
    N = vt[6:].T
    scale = MINI.f_max * np.linalg.norm(kin.AT)
    assert np.max(np.abs(kin.AT @ f + g)) <= 1e-12 * scale
    assert np.max(np.abs(N.T @ (f - MINI.f_ref))) <= 1e-12 * scale


def test_stationary_function_is_called_on_the_dof_rows():
    seen = {}

    def stationary(AT, g, f_ref, f_min, f_max):
        seen.update(AT=AT, g=g, limits=(f_ref, f_min, f_max))
        return np.full(AT.shape[1], f_ref)

    check = check_robot(shipped_robot("kntu_planar"), stationary)
    assert seen["AT"].shape == (3, 4) and seen["g"].shape == (3,)
    robot = shipped_robot("kntu_planar")
    assert seen["limits"] == (robot.f_ref, robot.f_min, robot.f_max)
    np.testing.assert_array_equal(check.f_fcn, np.full(4, robot.f_ref))


def test_coincident_proximal_anchors():
    a = MINI.a.copy()
    a[3] = a[0]
    check = check_robot(MINI.with_(a=a))
    assert "coincides with cable[1].a" in _errors(check)["cable[4].a"]


def test_cable_of_length_zero_at_home():
    home = np.r_[MINI.a[2] - MINI.b[2], 0.0, 0.0, 0.0]
    check = check_robot(MINI.with_(home=home))
    assert "length 0" in _errors(check)["cable[3].b"]
    assert not check.ok and check.lengths is None


def test_too_few_cables():
    keep = slice(0, 6)
    robot = MINI.with_(
        a=MINI.a[keep],
        b=MINI.b[keep],
        pulley_radius=MINI.pulley_radius[keep],
        swivel_axis=MINI.swivel_axis[keep],
    )
    check = check_robot(robot)
    assert "m > n = 6" in _errors(check)["cable"]
    assert check.nullspace_dim == 0


def test_singular_structure_matrix():
    # all distal anchors at the platform origin: the cables exert no moment (rank 3)
    check = check_robot(MINI.with_(b=np.zeros((8, 3))))
    message = _errors(check)["home.pose"]
    assert "singular" in message and "rank 3 of 6" in message
    assert check.condition > SINGULAR_COND


def test_infeasible_home():
    # 0.4 m along x: beyond the workspace border (182 mm on this line)
    check = check_robot(MINI.with_(home=np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])))
    errors = _errors(check)
    assert "not wrench-feasible" in errors["home.pose"] and not check.wrench_feasible
    assert "outside [f_min, f_max]" in errors["cables.f_ref"]
    assert check.to_dict()["ok"] is False


def test_too_heavy_platform():
    check = check_robot(MINI.with_(mass=20.0))  # 196 N against eight 25 N cables
    assert "misses the limits" in _errors(check)["home.pose"]


def test_pulley_model_undefined_at_home():
    # the distal anchor of cable 1 straight below its pulley, on the swivel axis
    b = MINI.b.copy()
    home = np.r_[MINI.a[0] - b[0] - np.array([0.0, 0.0, 0.3]), 0.0, 0.0, 0.0]
    check = check_robot(MINI.with_(home=home))
    assert "swivel axis" in _errors(check)["home.pose"]


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_shipped_robots_pass(name):
    robot = Robot.from_file(ROBOT_FILES[name])
    check = check_robot(robot)
    assert check.ok, [str(p) for p in check.problems]
    assert check.wrench_feasible and check.margin > 0
    assert "r0" in robot.points and np.array_equal(robot.points["r0"], robot.home)


def test_shipped_robot_classes():
    m_n = {k: (shipped_robot(k).m, shipped_robot(k).n) for k in ROBOT_FILES}
    assert m_n == {
        "ipanema_mini": (8, 6),
        "spatial7": (7, 6),
        "spatial12": (12, 6),
        "ipanema2_large": (8, 6),
        "kntu_planar": (4, 3),
    }
    large = shipped_robot("ipanema2_large")
    assert np.min(np.ptp(large.a, axis=0)) >= 3.0 and large.f_max >= 100.0
    with pytest.raises(KeyError, match="spatial7"):
        shipped_robot("ipanema_maxi")


def test_plant_calibrates_at_home_where_the_check_reports():
    # a robot whose home is not the origin (IPAnema 2 large: home 3 m up): the pretension the
    # plant's drives are calibrated to is the one robot check reports at home
    from cdpr import shipped_robot
    from plant_fmu.statics import calibration

    robot = shipped_robot("ipanema2_large")
    assert np.any(robot.home != 0.0)
    cal = calibration(robot)
    np.testing.assert_array_equal(cal.x_cal, robot.spatial_pose(robot.home))
    np.testing.assert_allclose(cal.f_cal, check_robot(robot).f_ik, rtol=0, atol=1e-12 * robot.f_max)


def test_default_motion_across_the_border_is_reported_and_must_be_declared():
    from cdpr import shipped_robot
    from cdpr.workspace import line_search

    mini = check_robot(MINI)
    motion = mini.default_motion
    # the Mini's r0 -> r3 leaves the workspace (declared): the border where line_search has it
    border = line_search(MINI, MINI.point("r3")[:3], step=motion["length"] / 20.0)
    assert motion["goal"] == "r3" and motion["leaves_workspace"] and motion["declared"]
    assert abs(motion["border"] - border) <= 1e-4  # both bisect to line_search's tol
    assert not [p for p in mini.problems if p.field == "trajectory.goal"]
    # the same goal on a robot that does not declare it: a warning naming the field
    robot = shipped_robot("spatial7")
    check = check_robot(robot.with_(trajectory_goal="r3"))
    (warning,) = [p for p in check.problems if p.field == "trajectory.goal"]
    assert not warning.error and "leaves_workspace = true" in warning.message and check.ok
    assert not check_robot(robot).default_motion["leaves_workspace"]  # its own goal r2: inside
