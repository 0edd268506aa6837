"""CASPR import: IPAnema 1, IPAnema 2, CoGiRo and KNTU planar (fixtures in tests/cdpr/caspr/,
numbers carried over from CASPR's model files) import, load and pass the robot check; what CASPR
does not carry is marked DEFAULT; models the importer cannot represent are refused naming the
element."""

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cdpr import Robot
from cdpr.caspr import CasprImportError, caspr_to_toml, read_caspr, scaled_defaults
from cdpr.check import check_robot
from cdpr.pose import rotation_matrix

FIXTURES = Path(__file__).parent / "caspr"
MODELS = ["IPAnema_1", "IPAnema_2", "CoGiRo", "KNTU_planar"]


def _files(name: str) -> tuple[Path, Path]:
    return FIXTURES / f"{name}_bodies.xml", FIXTURES / f"{name}_cables.xml"


def _import(name: str, tmp_path: Path, **kw) -> tuple[str, Robot]:
    text = caspr_to_toml(*_files(name), **kw)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return text, Robot.from_file(path)


@pytest.mark.parametrize("name", MODELS)
def test_import_load_check(name, tmp_path):
    text, robot = _import(name, tmp_path)
    check = check_robot(robot)
    assert check.ok, [str(p) for p in check.problems]
    assert check.wrench_feasible and check.nullspace_dim == robot.m - robot.n >= 1
    # the IK pretension solves Eq. 3 at home (residual at the rounding of forces ~ f_max)
    kin_AT, g = _AT_g(robot)
    assert np.max(np.abs(kin_AT @ check.f_ik + g)) <= 1e-9 * robot.f_max


def _AT_g(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    from cdpr import inverse_kinematics

    x6 = robot.spatial_pose(robot.home)
    kin = inverse_kinematics(robot, x6, "pulley")
    return robot.dof_rows(kin.AT), robot.dof_rows(robot.gravity_wrench(rotation_matrix(x6[3:])))


def test_ipanema1_numbers_carried_over(tmp_path):
    _, robot = _import("IPAnema_1", tmp_path)
    assert (robot.m, robot.n, robot.motion) == (8, 6, "spatial")
    assert robot.name == "IPAnema 1 (Fraunhofer IPA)"
    np.testing.assert_array_equal(robot.home, [0, 0, 1.0, 0, 0, 0])
    np.testing.assert_array_equal(robot.a[0], [-2.0, 1.5, 2.0])
    np.testing.assert_array_equal(robot.b[6], [0.06, -0.06, 0.0])
    assert (robot.mass, robot.f_min, robot.f_max) == (25.0, 0.0, 720.0)
    np.testing.assert_array_equal(robot.inertia, np.diag([14.0, 14.0, 14.0]))
    np.testing.assert_array_equal(robot.gravity, [0.0, 0.0, -9.81])
    assert not robot.has_pulleys


def test_cogiro_inertia_and_com(tmp_path):
    _, robot = _import("CoGiRo", tmp_path)
    np.testing.assert_array_equal(robot.center_of_mass, [-0.034, -0.013, 0.264])
    np.testing.assert_array_equal(
        robot.inertia,
        [[36.598, -0.453, 3.012], [-0.453, 35.982, -1.539], [3.012, -1.539, 25.439]],
    )
    assert (robot.f_min, robot.f_max, robot.mass) == (100.0, 5000.0, 91.058)
    np.testing.assert_array_equal(robot.home, [0, 0, 2.0, 0, 0, 0])


def test_planar_model(tmp_path):
    _, robot = _import("KNTU_planar", tmp_path)
    assert (robot.m, robot.n, robot.motion, robot.dof_index) == (4, 3, "planar", (0, 1, 5))
    np.testing.assert_array_equal(robot.home, [0.0, 0.0, 0.0])
    assert robot.inertia[2, 2] == 0.1
    np.testing.assert_array_equal(robot.b[0], [-0.15, 0.0, 0.0])


def test_defaults_are_marked(tmp_path):
    text, robot = _import("IPAnema_2", tmp_path)
    d = scaled_defaults(robot.f_min, robot.f_max)
    defaulted = {
        "cycle_time": robot.cycle_time,
        "k_c": robot.k_c,
        "eta": robot.eta,
        "f_ref": robot.f_ref,
        "radius": robot.winch_radius,
        "inertia": robot.winch_inertia,
        "friction": robot.winch_friction,
        "torque_limit": robot.torque_limit,
        "kv": robot.extras["drive"]["kv"],
        "ki": robot.extras["drive"]["ki"],
    }
    lines = _lines_by_key(text)
    for key, value in defaulted.items():
        # written with 6 significant digits: relative error <= 5e-6
        assert value == pytest.approx(d[key], rel=5e-6), key
        section = "winch" if key in ("radius", "inertia", "friction", "torque_limit") else None
        line = lines[(section, key)] if section else _only(lines, key)
        assert "# DEFAULT" in line, line
    for key in ("f_min", "f_max", "mass"):
        line = _only(lines, key)
        assert "DEFAULT" not in line and "IPAnema_2_" in line, line
    assert text.count("pulley_radius = 0.0  # DEFAULT") == robot.m


def _lines_by_key(text: str) -> dict[tuple[str, str], str]:
    """(section, key) -> the line assigning it (first line of a multi-line value)."""
    out, section = {}, ""
    for line in text.splitlines():
        if m := re.match(r"\[+([a-z_]+)\]+", line):
            section = m.group(1)
        elif m := re.match(r"([a-z_]+) = ", line):
            out.setdefault((section, m.group(1)), line)
    return out


def _only(lines: dict[tuple[str, str], str], key: str) -> str:
    (line,) = [v for (_, k), v in lines.items() if k == key]
    return line


def test_scaled_defaults_reproduce_the_mini():
    # at the Mini's rating the scaling rules give the Mini's own values (its robot file)
    from cdpr import ipanema_mini

    mini = ipanema_mini()
    d = scaled_defaults(mini.f_min, mini.f_max)
    assert d["k_c"] == pytest.approx(mini.k_c, rel=1e-12)
    assert d["eta"] == pytest.approx(mini.eta, rel=1e-12)
    assert d["f_ref"] == mini.f_ref
    assert d["radius"] == pytest.approx(mini.winch_radius, rel=1e-12)
    assert d["inertia"] == pytest.approx(mini.winch_inertia, rel=1e-12)
    assert d["friction"] == pytest.approx(mini.winch_friction, rel=1e-12)
    assert d["torque_limit"] == pytest.approx(mini.torque_limit, rel=1e-12)
    assert d["kv"] == pytest.approx(mini.extras["drive"]["kv"], rel=1e-12)
    assert d["ki"] == pytest.approx(mini.extras["drive"]["ki"], rel=1e-12)


def _variant(tmp_path: Path, name: str, bodies=None, cables=None) -> tuple[Path, Path]:
    b, c = _files(name)
    bt, ct = b.read_text(), c.read_text()
    if bodies:
        bt = bodies(bt)
    if cables:
        ct = cables(ct)
    (tmp_path / "b.xml").write_text(bt)
    (tmp_path / "c.xml").write_text(ct)
    return tmp_path / "b.xml", tmp_path / "c.xml"


def test_quaternion_joint(tmp_path):
    t = 0.3
    q = f"0 0 3.0 {math.cos(t / 2)} 0 0 {math.sin(t / 2)}"
    for jtype in ("SPATIAL_QUATERNION", "SPATIAL"):
        b, c = _variant(
            tmp_path,
            "IPAnema_2",
            bodies=lambda s, jtype=jtype: s.replace(
                'type="SPATIAL_EULER_XYZ" q_initial="0 0 3.0 0 0 0"',
                f'type="{jtype}" q_initial="{q}"',
            ),
        )
        model = read_caspr(b, c)
        assert model.joint == "SPATIAL_QUATERNION"
        # the rotation about z by t: R from the angles equals R_z(t) to a few eps
        np.testing.assert_allclose(
            rotation_matrix(model.home[3:]), rotation_matrix([0, 0, t]), atol=1e-15 * 8
        )
        np.testing.assert_array_equal(model.home[:3], [0, 0, 3.0])


def test_spatial_six_values_is_euler(tmp_path):
    b, c = _variant(
        tmp_path, "IPAnema_2", bodies=lambda s: s.replace('"SPATIAL_EULER_XYZ"', '"SPATIAL"')
    )
    np.testing.assert_array_equal(read_caspr(b, c).home, [0, 0, 3.0, 0, 0, 0])


def test_parent_location_and_com_reference(tmp_path):
    b, c = _variant(
        tmp_path,
        "KNTU_planar",
        bodies=lambda s: s.replace(
            "<com_location>0.0 0.0 0.0</com_location>", "<com_location>0.01 0.02 0.0</com_location>"
        ).replace("<location>0.0 0.0 0.0</location>", "<location>0.1 -0.2 0.0</location>"),
    )
    model = read_caspr(b, c)
    np.testing.assert_allclose(model.home, [0.1, -0.2, 0.0], rtol=0, atol=0)
    # attachment_reference="com": CASPR's location is from the centre of mass
    np.testing.assert_allclose(model.b[0], [-0.15 + 0.01, 0.02, 0.0], rtol=0, atol=1e-17)


def test_inertia_about_the_joint(tmp_path):
    b, c = _variant(tmp_path, "IPAnema_2", bodies=lambda s: s.replace('ref="com"', 'ref="joint"'))
    model = read_caspr(b, c)
    # parallel-axis theorem with c = (0, 0, 0.5), m = 10: I_G = I_O - m (c.c I - c c^T)
    np.testing.assert_allclose(model.inertia, np.diag([1 - 2.5, 1 - 2.5, 1.0]), atol=1e-15)


REFUSED = [
    (
        "IPAnema_2",
        lambda s: s.replace("</link_rigid>", "</link_rigid><link_rigid num='2' name='x'/>", 1),
        None,
        "2 <link_rigid> elements",
    ),
    (
        "IPAnema_2",
        lambda s: s.replace('"SPATIAL_EULER_XYZ"', '"S_EULER_XYZ"'),
        None,
        'joint type="S_EULER_XYZ"',
    ),
    (
        "IPAnema_2",
        None,
        lambda s: s.replace(
            '<cable_ideal name="cable 3"', '<cable_linear_spring name="cable 3"'
        ).replace(
            '</cable_ideal>\n    <cable_ideal name="cable 4"',
            '</cable_linear_spring>\n    <cable_ideal name="cable 4"',
        ),
        '<cable_linear_spring name="cable 3">',
    ),
    (
        "IPAnema_2",
        None,
        lambda s: s.replace(
            "<attachment><link>1</link><location>0.65 0.125 0.25</location>",
            "<attachment><link>2</link><location>0.65 0.125 0.25</location>",
        ),
        "<link>2</link>",
    ),
    (
        "IPAnema_2",
        None,
        lambda s: s.replace(
            "<attachment><link>1</link><location>0.65 0.125 0.25</location></attachment>",
            "<attachment><link>1</link><location>0.65 0.125 0.25</location></attachment>"
            "<attachment><link>1</link><location>0 0 0</location></attachment>",
        ),
        '<cable_ideal name="cable 2"> in cable set "original": has 3 <attachment>',
    ),
]


@pytest.mark.parametrize(("name", "bodies", "cables", "named"), REFUSED)
def test_refused_naming_the_element(tmp_path, name, bodies, cables, named):
    b, c = _variant(tmp_path, name, bodies, cables)
    with pytest.raises(CasprImportError) as exc:
        caspr_to_toml(b, c)
    message = str(exc.value)
    assert named in message and "\n" not in message, message


def test_cable_set_choice_and_refusals():
    bodies, cables = _files("IPAnema_1")
    # the IROS set is another geometry ...
    model = read_caspr(bodies, cables)
    assert model.cable_set == "original"
    # ... whose cable 6 has another force_max (200 N, the others 720 N): one range per file
    with pytest.raises(CasprImportError, match=r'<cable_ideal name="cable 6">.*differ'):
        read_caspr(bodies, cables, cable_set="IROS_CASPR_2016")
    with pytest.raises(CasprImportError, match=r'no <cable_set id="nope">.*original'):
        read_caspr(bodies, cables, cable_set="nope")
    with pytest.raises(CasprImportError, match="not found"):
        read_caspr(FIXTURES / "missing_bodies.xml", cables)


def test_written_file_is_valid_toml_with_sources(tmp_path):
    text, _ = _import("CoGiRo", tmp_path)
    data = tomllib.loads(text)
    assert len(data["cable"]) == 8
    assert "CoGiRo_cables.xml" in text and 'cable set "original"' in text
