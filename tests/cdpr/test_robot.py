"""Robot description: the shipped IPAnema Mini loads; bad files are refused naming the field."""

import copy
import tomllib

import numpy as np
import pytest

from cdpr import IPANEMA_MINI_FILE, Robot, RobotFileError, ipanema_mini


@pytest.fixture(scope="module")
def raw() -> dict:
    with IPANEMA_MINI_FILE.open("rb") as fh:
        return tomllib.load(fh)


def test_ipanema_mini_matches_paper():
    robot = ipanema_mini()
    assert robot.m == 8 and robot.n == 6
    # Table 1, mm -> m
    assert robot.a[0] == pytest.approx([0.5, -0.3775, 0.447])
    assert robot.a[6] == pytest.approx([-0.5315, 0.3445, -0.447])
    assert robot.b[4] == pytest.approx([0.022, -0.040, 0.0825])
    assert (robot.k_c, robot.eta) == (28500.0, 200.0)
    assert (robot.f_min, robot.f_max, robot.f_ref) == (10.0, 25.0, 17.5)
    assert robot.mass == 0.25 and robot.cycle_time == 0.001
    np.testing.assert_allclose(np.linalg.norm(robot.swivel_axis, axis=1), 1.0)


def test_from_file_roundtrip(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_bytes(IPANEMA_MINI_FILE.read_bytes())
    assert Robot.from_file(path) == ipanema_mini()


def _refused(raw: dict, mutate, field: str) -> None:
    data = copy.deepcopy(raw)
    mutate(data)
    with pytest.raises(RobotFileError, match=field):
        Robot.from_dict(data)


@pytest.mark.parametrize(
    "path",
    ["platform", "cables", "winch", "cable", "gravity", "cycle_time"],
)
def test_missing_table_or_field(raw, path):
    _refused(raw, lambda d: d.pop(path), f"missing field '{path}'")


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ("platform", "mass"),
        ("platform", "inertia"),
        ("platform", "center_of_mass"),
        ("cables", "k_c"),
        ("cables", "eta"),
        ("cables", "f_min"),
        ("cables", "f_max"),
        ("cables", "f_ref"),
        ("winch", "radius"),
        ("winch", "inertia"),
        ("winch", "friction"),
        ("winch", "torque_limit"),
    ],
)
def test_missing_field(raw, table, key):
    _refused(raw, lambda d: d[table].pop(key), rf"missing field '{table}\.{key}'")


@pytest.mark.parametrize("key", ["a", "b", "pulley_radius", "swivel_axis"])
def test_missing_cable_field(raw, key):
    _refused(raw, lambda d: d["cable"][2].pop(key), rf"missing field 'cable\[3\]\.{key}'")


def test_wrong_shape_anchor(raw):
    _refused(raw, lambda d: d["cable"][0].update(a=[0.5, 0.3]), r"cable\[1\]\.a' must have shape")


def test_wrong_shape_inertia(raw):
    _refused(
        raw,
        lambda d: d["platform"].update(inertia=[1e-4, 1e-4, 1e-4]),
        r"platform\.inertia' must have shape",
    )


def test_wrong_shape_gravity(raw):
    _refused(raw, lambda d: d.update(gravity=[0.0, -9.81]), "'gravity' must have shape")


def test_too_few_cables(raw):
    _refused(raw, lambda d: d.update(cable=d["cable"][:6]), "m > n")


def test_non_positive_stiffness(raw):
    _refused(raw, lambda d: d["cables"].update(k_c=0.0), r"cables\.k_c' must be > 0")


def test_non_positive_mass(raw):
    _refused(raw, lambda d: d["platform"].update(mass=-1.0), r"platform\.mass' must be > 0")


def test_f_min_not_below_f_max(raw):
    _refused(raw, lambda d: d["cables"].update(f_min=25.0), "need f_min < f_max")


def test_f_ref_outside_limits(raw):
    _refused(raw, lambda d: d["cables"].update(f_ref=30.0), r"cables\.f_ref' = 30.0 lies outside")


def test_inertia_not_positive_definite(raw):
    _refused(
        raw,
        lambda d: d["platform"].update(inertia=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]),
        "symmetric positive definite",
    )


def test_non_numeric(raw):
    _refused(raw, lambda d: d["cables"].update(eta="much"), r"cables\.eta' must be a number")


def test_unknown_table(raw):
    _refused(raw, lambda d: d.update(platfrom={}), "unknown field")


def test_missing_file(tmp_path):
    with pytest.raises(RobotFileError, match="not found"):
        Robot.from_file(tmp_path / "nope.toml")


def test_gravity_wrench_with_payload():
    robot = ipanema_mini()
    g0 = robot.gravity_wrench(np.eye(3))
    assert g0[:3] == pytest.approx([0, 0, -0.25 * 9.81])
    assert g0[3:] == pytest.approx([0, 0, 0])
    g = robot.gravity_wrench(np.eye(3), extra_mass=1.0, extra_offset=np.array([0.1, 0, 0]))
    # moment about r of 1 kg at x = 0.1 m under gravity -z: (0.1, 0, 0) x (0, 0, -9.81)
    assert g[3:] == pytest.approx([0.0, 0.981, 0.0])


def test_mini_home_and_points_are_eq21():
    robot = ipanema_mini()
    np.testing.assert_array_equal(robot.home, np.zeros(6))
    assert list(robot.points) == ["r0", "r1", "r2", "r3"]
    # Eq. 21, written out here independently of the file
    eq21 = {
        "r0": (0.0, 0.0, 0.0),
        "r1": (0.180, 0.140, 0.100),
        "r2": (0.180, 0.0, 0.0),
        "r3": (-0.140, 0.150, -0.035),
    }
    for key, xyz in eq21.items():
        np.testing.assert_array_equal(robot.points[key], [*xyz, 0.0, 0.0, 0.0])
    from cdpr import POSITIONS, R1

    assert POSITIONS == eq21 and R1 == eq21["r1"]
    assert robot.point("home") is robot.home and robot.point("r2") is robot.points["r2"]
    with pytest.raises(KeyError, match="r0, r1, r2, r3"):
        robot.point("r9")
    assert not robot.home.flags.writeable and not robot.points["r1"].flags.writeable
    assert robot.dof_index == (0, 1, 2, 3, 4, 5)


def test_home_defaults_to_zeros(raw):
    data = copy.deepcopy(raw)
    del data["home"], data["points"], data["trajectory"]  # its goal is a point
    robot = Robot.from_dict(data)
    np.testing.assert_array_equal(robot.home, np.zeros(6))
    assert robot.points == {}


def test_home_from_file(raw):
    data = copy.deepcopy(raw)
    data["home"]["pose"] = [0.01, 0.0, -0.02, 0.0, 0.0, 0.1]
    np.testing.assert_array_equal(Robot.from_dict(data).home, [0.01, 0.0, -0.02, 0.0, 0.0, 0.1])


def test_home_wrong_shape(raw):
    _refused(raw, lambda d: d["home"].update(pose=[0.0, 0.0, 0.0]), r"'home\.pose' must have shape")


def test_home_unknown_key(raw):
    _refused(raw, lambda d: d["home"].update(pos=[0.0] * 6), r"unknown field\(s\): home\.pos")


def test_point_wrong_shape(raw):
    _refused(raw, lambda d: d["points"].update(r1=[0.1, 0.2]), r"'points\.r1' must have shape")


def test_point_not_numeric(raw):
    _refused(raw, lambda d: d["points"].update(r1="far"), r"'points\.r1' must be numeric")


def test_unknown_motion(raw):
    _refused(raw, lambda d: d["platform"].update(motion="spherical"), r"platform\.motion")


def test_points_take_part_in_equality(raw):
    data = copy.deepcopy(raw)
    data["points"]["r1"] = [0.18, 0.14, 0.101, 0.0, 0.0, 0.0]
    assert Robot.from_dict(data) != ipanema_mini()
    data = copy.deepcopy(raw)
    data["home"]["pose"] = [0.0, 0.0, 0.001, 0.0, 0.0, 0.0]
    assert Robot.from_dict(data) != ipanema_mini()


def _planar_data() -> dict:
    from cdpr import ROBOT_FILES

    with ROBOT_FILES["kntu_planar"].open("rb") as fh:
        return tomllib.load(fh)


def test_planar_robot_loads_as_embedded_spatial():
    robot = Robot.from_dict(_planar_data())
    assert (robot.motion, robot.n, robot.m, robot.dof_index) == ("planar", 3, 4, (0, 1, 5))
    np.testing.assert_array_equal(robot.a[0], [-1.12, -1.05, 0.0])  # [x, y] -> z = 0
    np.testing.assert_array_equal(robot.inertia, 0.1 * np.eye(3))
    np.testing.assert_array_equal(robot.home, np.zeros(3))
    np.testing.assert_array_equal(robot.spatial_pose([0.1, 0.2, 0.3]), [0.1, 0.2, 0, 0, 0, 0.3])
    np.testing.assert_array_equal(robot.dof_rows(np.arange(6.0)), [0.0, 1.0, 5.0])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        robot.spatial_pose(np.zeros(6))


def test_planar_refusals():
    data = _planar_data()
    _refused(data, lambda d: d.update(cable=d["cable"][:3]), r"m > n = 3")
    _refused(
        data,
        lambda d: d["platform"].update(inertia=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        r"platform\.inertia' must be a number",
    )
    _refused(
        data, lambda d: d["home"].update(pose=[0.0] * 6), r"'home\.pose' must have shape \(3,\)"
    )
    _refused(data, lambda d: d["cable"][0].update(a=[1.0]), r"cable\[1\]\.a' must have shape")


def test_spatial_robot_needs_3_vectors(raw):
    _refused(raw, lambda d: d["cable"][0].update(b=[0.02, 0.04]), r"cable\[1\]\.b' must have shape")


@pytest.mark.parametrize(
    ("table", "key"),
    [("platform", "motoin"), ("cables", "f_maxx"), ("winch", "radus"), ("study", "payload")],
)
def test_misspelt_key_in_a_table_is_refused(raw, table, key):
    # a misspelt key would otherwise leave its default in force without a word
    _refused(raw, lambda d: d.setdefault(table, {}).update({key: 1.0}), rf"{table}\.{key}")


def test_misspelt_key_in_a_cable_is_refused(raw):
    _refused(raw, lambda d: d["cable"][2].update(pulley_radus=0.0), r"cable\[3\]\.pulley_radus")


def test_study_table_is_read(raw):
    data = copy.deepcopy(raw)
    data["study"] = {"payload_mass": 1.5}
    assert Robot.from_dict(data).extras["study"] == {"payload_mass": 1.5}


def test_default_goal_is_the_files_trajectory_goal_else_the_first_point_away_from_home(raw):
    mini = ipanema_mini()
    assert mini.default_goal_name == "r3" and mini.leaves_workspace  # the paper's trajectory 3
    data = copy.deepcopy(raw)
    del data["trajectory"]
    robot = Robot.from_dict(data)
    # r0 is home itself: the first point away from it
    assert robot.default_goal_name == "r1" and not robot.leaves_workspace
    np.testing.assert_array_equal(robot.default_goal, mini.point("r1"))
    del data["points"]
    assert Robot.from_dict(data).default_goal_name == "home"  # no point: no motion


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"goal": "r9"}, r"trajectory\.goal' = 'r9' is not a name of \[points\]"),
        ({"goal": [0.1, 0.0, 0.0]}, r"trajectory\.goal' must be a name"),
        ({"leaves_workspace": "yes"}, r"trajectory\.leaves_workspace' must be true or false"),
        ({"gaol": "r2"}, r"trajectory\.gaol"),
    ],
)
def test_trajectory_table_refusals(raw, table, message):
    _refused(raw, lambda d: d.update(trajectory=table), message)


def test_default_motion_profile(raw):
    mini = ipanema_mini()
    assert (mini.trajectory_v_max, mini.trajectory_a_max) == (1.0, 27.0)  # Section 4.4
    data = copy.deepcopy(raw)
    data["trajectory"].update(v_max=0.5, a_max=5.0)
    robot = Robot.from_dict(data)
    assert (robot.trajectory_v_max, robot.trajectory_a_max) == (0.5, 5.0)
    _refused(raw, lambda d: d["trajectory"].update(a_max=0.0), r"trajectory\.a_max' must be > 0")
