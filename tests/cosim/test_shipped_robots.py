"""Every shipped robot besides the Mini and the three CASPR models imported (IPAnema 1,
IPAnema 2, CoGiRo; issue 20, Done when): ``robot check`` passes, ``build --robot`` writes valid
FMUs, and the built loop CdprFcn.ssp with nothing but its start values (the default motion home
-> ``trajectory.goal`` of the robot file) runs stable in the project's master and equal in
fmpy's own SSP simulator.

The Mini's own build is covered by tests/third_party (the master matrix, the SSP archive).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from cdpr import Robot
from cdpr.caspr import caspr_to_toml
from cdpr.robot import ROBOT_FILES
from sims.cli.robot import check_file
from sims.cosim.build import SSP_FILE, build_all
from sims.cosim.ssp import compare_with_master
from trajectory_fmu.profile import PointToPoint

CASPR = Path(__file__).parents[1] / "cdpr" / "caspr"
ROBOTS = [name for name in ROBOT_FILES if name != "ipanema_mini"]
ROBOTS += ["caspr:IPAnema_1", "caspr:IPAnema_2", "caspr:CoGiRo"]
STEP = 1e-3
SETTLE = 0.2  # s after the motion's end: the loop's transients decay within ~0.1 s
BELOW_F_MIN, ABOVE_F_MAX = 1.0, 5.0  # N, issue 20 item 2's "stable within limits"
# fmpy.ssp and the project's master are both Jacobi over the same binaries; they differ by
# fmpy's accumulated time (time += h, ~1e-16 s per step) through the loop: 1e-12..1e-10 N
# measured. A master error (a step of delay, start values fed instead of initial outputs) is
# 1e-3 N or more (tests/third_party/test_masters.py): 1e-6 N separates the two.
DF_MAX = 1e-6


@pytest.fixture(scope="module", params=ROBOTS)
def built(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """(robot, its check, build folder) for one shipped robot or imported CASPR model."""
    name = request.param
    out = tmp_path_factory.mktemp(f"build_{name.replace(':', '_')}")
    if name.startswith("caspr:"):
        model = name.removeprefix("caspr:")
        path = out.parent / f"{model}.toml"
        text = caspr_to_toml(CASPR / f"{model}_bodies.xml", CASPR / f"{model}_cables.xml")
        path.write_text(text)
    else:
        path = ROBOT_FILES[name]
    check = check_file(path)
    if check["ok"]:
        build_all(out, path)
    return Robot.from_file(path), check, out


def test_robot_check_passes(built: tuple) -> None:
    robot, check, _ = built
    errors = [p for p in check["problems"] if p["severity"] == "error"]
    assert check["ok"] and not errors, errors
    assert (check["m"], check["n"]) == (robot.m, robot.n) and check["wrench_feasible"]
    assert not check["default_motion"]["leaves_workspace"]  # none of these declares it


def test_the_build_is_for_the_robot(built: tuple) -> None:
    robot, _, out = built
    for name in ("Trajectory", "CdprPlant", "FcnController", "FcnControllerNative"):
        assert (out / f"{name}.fmu").is_file(), name
    with zipfile.ZipFile(out / "Trajectory.fmu") as zf:
        xml = zf.read("modelDescription.xml").decode()
    goal = robot.spatial_pose(robot.default_goal)
    for i, value in enumerate(goal, start=1):  # the default motion's goal is the file's
        assert f'name="x_goal[{i}]"' in xml
        assert float(_start(xml, f"x_goal[{i}]")) == value


def _start(xml: str, name: str) -> str:
    head, _, tail = xml.partition(f'name="{name}"')
    assert tail, name
    return tail.split('start="', 1)[1].split('"', 1)[0]


def test_default_loop_with_start_values_in_two_masters(built: tuple) -> None:
    robot, _, out = built
    x0, x1 = robot.spatial_pose(robot.home), robot.spatial_pose(robot.default_goal)
    profile = PointToPoint(x0, x1, robot.trajectory_v_max, robot.trajectory_a_max, 0.0)
    stop = round(profile.t_end + SETTLE, 3)  # a multiple of the step
    cmp = compare_with_master(out / SSP_FILE, stop, STEP)
    forces = np.column_stack([cmp.master[f"Plant.f[{i}]"] for i in range(1, robot.m + 1)])
    assert np.all(np.isfinite(forces))
    lo, hi = float(forces.min()), float(forces.max())
    assert robot.f_min - BELOW_F_MIN <= lo and hi <= robot.f_max + ABOVE_F_MAX, (lo, hi)
    # the platform went where the robot file sends it
    x_des = np.column_stack([cmp.master[f"Trajectory.x_des[{i}]"] for i in range(1, 7)])
    np.testing.assert_allclose(x_des[-1], x1, rtol=0, atol=1e-12)
    df = cmp.max_abs_diff("Plant.f")
    print(f"{robot.name}: forces {lo:.4g} .. {hi:.4g} N, fmpy.ssp max |df| = {df:.3g} N")
    assert df <= DF_MAX
