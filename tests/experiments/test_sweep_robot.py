"""``cdpr-fcn sweep --robot FILE``: a sweep on a robot other than the IPAnema Mini.

Without FMUs: the Mini's spec, ids and index ranges are unchanged; on another robot the point
ids carry the robot, ``[1:m]`` ranges take its m (the shipped 12-cable ``spatial12``), points
are its names or coordinates (``robots/mini_x2.toml``, whose points are p1..p3, so the Mini's
names mean nothing there), and a preset or controller made for the Mini is refused in one line
before anything is built. With FMUs built once per session for the shipped 8-cable
``ipanema2_large`` (CASPR's IPAnema 2: limits 10-200 N, f_ref 105 N, unlike the Mini's 10-25 N
and 17.5 N): a two-point disturbance sweep on one Dask worker judges every point by the robot's
limits, places the robot's payload, equals the same run in-process, and refuses FMUs built for
another robot.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cdpr import Robot, ipanema_mini, shipped_robot
from cdpr.forces import violation_p
from sims.cli import main
from sims.experiments.scenarios import (
    P_SCALE,
    Settings,
    built_for,
    disturbance,
    robot_hash,
)
from sims.experiments.study import default_payload
from sims.experiments.sweep import (
    SpecError,
    estimated_steps,
    expand_points,
    for_robot,
    parse_spec,
    run_sweep,
)

X2_FILE = Path(__file__).parent / "robots" / "mini_x2.toml"

TINY = {"t_place": 0.2, "t_hold": 0.2, "t_after": 0.05, "window": 0.1}


def _disturbance(position: Any = "p1", **more: Any) -> dict[str, Any]:
    return {
        "sweep": {"experiment": "disturbance"},
        "fixed": {"position": position, **TINY, **more},
        "grid": {"controller": ["ik", "fcn"]},
    }


@pytest.fixture(scope="module")
def x2() -> Robot:
    return Robot.from_file(X2_FILE)


def robot_build(tmp_path_factory: pytest.TempPathFactory, robot_file: Path) -> Path:
    """FMUs built for ``robot_file`` once per test session (shared by the modules that ask for
    the same robot: a build takes up to a minute)."""
    from sims.cosim.build import build_all, is_stale

    robot = Robot.from_file(robot_file)
    out = tmp_path_factory.getbasetemp() / f"robot-fmus-{robot_hash(robot)[:8]}"
    if not (out / "CdprPlant.fmu").is_file() or is_stale(out) or not built_for(robot, out):
        build_all(out, robot_file)
    return out


@pytest.fixture(scope="module")
def large() -> Robot:
    return shipped_robot("ipanema2_large")


@pytest.fixture(scope="module")
def large_fmus(tmp_path_factory: pytest.TempPathFactory, large: Robot) -> Path:
    return robot_build(tmp_path_factory, Path(large.source))


# --- without FMUs ---------------------------------------------------------------------------


def test_the_mini_keeps_its_spec_and_ids() -> None:
    spec = parse_spec(_disturbance("r1", mass=2.916))
    ids = [p.id for p in expand_points(spec)]
    assert for_robot(spec, None) is spec
    assert for_robot(spec, ipanema_mini()) is spec
    assert [p.id for p in expand_points(for_robot(spec, ipanema_mini()))] == ids


def test_ids_carry_the_robot_and_ranges_its_m(x2: Robot) -> None:
    mini = parse_spec(_disturbance("p1", mass=1.0))
    on_x2 = for_robot(mini, x2)
    assert on_x2.robot_sha256 == robot_hash(x2)
    mini_ids = {p.id for p in expand_points(mini)}
    x2_points = expand_points(on_x2)
    # the same parameters, another robot: other ids (a shared cache never mixes robots)
    assert [p.parameters for p in x2_points] == [p.parameters for p in expand_points(mini)]
    assert mini_ids.isdisjoint(p.id for p in x2_points)
    assert [p.id for p in expand_points(for_robot(mini, x2))] == [p.id for p in x2_points]

    twelve = shipped_robot("spatial12")
    data = _disturbance("r1", mass=1.0)
    data["fixed"]["Plant.zero_offset[1:m]"] = 1e-5
    data["fixed"]["Plant.anchor_error[1:3m]"] = 0.0
    point = expand_points(parse_spec(data))[0]
    # without a robot the ranges are the Mini's m = 8
    assert sum(k.startswith("Plant.zero_offset[") for k in point.parameters) == 8
    assert sum(k.startswith("Plant.anchor_error[") for k in point.parameters) == 24
    on_twelve = expand_points(for_robot(parse_spec(data), twelve))[0].parameters
    assert sum(k.startswith("Plant.zero_offset[") for k in on_twelve) == twelve.m == 12
    assert sum(k.startswith("Plant.anchor_error[") for k in on_twelve) == 3 * twelve.m
    assert "Plant.zero_offset[12]" in on_twelve and "Plant.zero_offset[13]" not in on_twelve


@pytest.mark.parametrize(
    "data, message",
    [
        (_disturbance(preset="table2"), r"\[fixed\] 'preset'.*table2.*IPAnema Mini.*Mini x2"),
        (
            {**_disturbance(), "grid": {"controller": ["fcn", "mpc"]}},
            r"\[grid\] 'controller'.*MPC.*only on the IPAnema Mini.*Mini x2",
        ),
        (_disturbance("r1"), r"\[fixed\] 'position'.*no point 'r1'.*home, p1, p2, p3"),
    ],
)
def test_what_was_made_for_the_mini_is_refused_in_one_line(
    x2: Robot, data: dict[str, Any], message: str
) -> None:
    with pytest.raises(SpecError, match=message) as info:
        for_robot(parse_spec(data), x2)
    assert "\n" not in str(info.value)


def test_points_by_name_or_coordinates_and_the_robots_payload(x2: Robot) -> None:
    data = _disturbance()
    del data["fixed"]["position"]
    data["grid"]["position"] = ["p2", "home", [0.1, 0.0, 0.05]]
    spec = for_robot(parse_spec(data), x2)
    # no mass given: the payload `cdpr-fcn run disturbance --robot` places
    assert spec.fixed["mass"] == default_payload(x2)
    assert {json.dumps(p.parameters["position"]) for p in expand_points(spec)} == {
        '"p2"',
        '"home"',
        "[0.1, 0.0, 0.05]",
    }
    # a trajectory's cost is its line from the robot's home to its point (p2: 0.36 m along x)
    traj = {"target": "p2", "speed": 0.5, "controller": "fcn", "t_start": 0.1, "t_after": 0.1}
    steps = estimated_steps("trajectory", traj, x2)
    from trajectory_fmu.profile import DEFAULT_A_MAX, PointToPoint

    profile = PointToPoint(np.zeros(6), x2.points["p2"], 0.5, DEFAULT_A_MAX, 0.1)
    assert steps == pytest.approx((profile.t_end + 0.1) / 1e-3)


def test_a_robot_without_a_default_payload_needs_a_mass() -> None:
    # the planar KNTU robot's home holds any weight normal to its plane: no payload limit
    planar = shipped_robot("kntu_planar")
    with pytest.raises(SpecError, match="no default payload.*set mass = KG"):
        for_robot(parse_spec(_disturbance("r1")), planar)
    spec = for_robot(parse_spec(_disturbance("r1", mass=1.0)), planar)
    assert spec.fixed["mass"] == 1.0 and spec.m == planar.m == 4


def test_cli_refuses_a_mini_preset_before_building(tmp_path: Path, capsys: Any) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(
        '[sweep]\nexperiment = "disturbance"\n[fixed]\nposition = "r1"\ncontroller = "fcn"\n'
        'preset = "table2"\n'
    )
    fmus = tmp_path / "fmus"
    robot = str(shipped_robot("spatial12").source)
    code = main(["sweep", str(spec), "--robot", robot, "--fmu-dir", str(fmus)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "table2" in err and "Spatial 12" in err, err
    assert not fmus.exists()  # nothing was built


# --- with FMUs built for the robot ----------------------------------------------------------


def test_sweep_on_the_robot_judges_by_its_limits(
    large: Robot, large_fmus: Path, tmp_path: Path
) -> None:
    spec = for_robot(parse_spec(_disturbance("r0")), large)
    out = tmp_path / "sweep"
    result = run_sweep(spec, large_fmus, out, workers=1, progress=False, log=lambda m: None)
    assert (result["done"], result["failed"]) == (2, 0)
    assert (result["robot"], result["f_min"], result["f_max"], result["f_ref"]) == (
        large.name,
        large.f_min,
        large.f_max,
        large.f_ref,
    )
    mini = ipanema_mini()
    for point in expand_points(spec):
        record = json.loads((out / "points" / f"{point.id}.json").read_text())
        assert record["robot"] == {"name": large.name, "sha256": robot_hash(large)}
        s = record["summary"]
        assert s["mass"] == default_payload(large)
        f, f_w = np.array(s["f_cables"]), np.array(s["f_cables_w"])
        # Eq. 12 of the stationary forces against the robot's limits: the same function on the
        # same numbers, so equal to rounding only
        assert s["p"] == pytest.approx(violation_p(f, large.f_min, large.f_max, P_SCALE), rel=1e-12)
        assert s["p_w"] == pytest.approx(
            violation_p(f_w, large.f_min, large.f_max, P_SCALE), rel=1e-12
        )
        assert s["f_mean"] == pytest.approx(f.mean(), rel=1e-12)
        # ...which the Mini's limits (10-25 N) would not give: the check above discriminates
        assert s["p"] != pytest.approx(violation_p(f, mini.f_min, mini.f_max, P_SCALE))
        # the sweep's point is the in-process run of the same experiment on the robot
        alone, _ = disturbance(
            "r0",
            point.parameters["controller"],
            Settings(fmu_dir=large_fmus, robot=large, progress=False),
            mass=s["mass"],
            **TINY,
        )
        same = {k: v for k, v in s.items() if k != "wall_s"}
        assert same == {k: v for k, v in alone.items() if k in same}
    with (out / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and all(float(r["mass"]) == default_payload(large) for r in rows)


def test_fmus_of_another_robot_are_refused(large_fmus: Path, tmp_path: Path) -> None:
    twelve = shipped_robot("spatial12")
    spec = for_robot(parse_spec(_disturbance("r1", mass=1.0)), twelve)
    with pytest.raises(SpecError, match="not built for robot 'Spatial 12"):
        run_sweep(spec, large_fmus, tmp_path, workers=1, progress=False, log=lambda m: None)
