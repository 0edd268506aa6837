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
