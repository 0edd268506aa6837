"""``study --quick`` on two shipped robots besides the Mini (issue 20 item 5): the 7-cable
spatial robot (m - n = 1) and the planar KNTU robot (m = 4, n = 3, moving in a horizontal plane,
so that no payload loads its cables).

Each robot's FMUs are built once and its study runs once per module; the tests assert on what
the study reports (study.json, report.md) against the statics and the runs it reports.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cdpr import Robot, shipped_robot
from cdpr.workspace import line_search
from sims.cli import main
from sims.experiments.scenarios import (
    Settings,
    built_for,
    disturbance,
    robot_hash,
    robot_home,
    robot_points,
)
from sims.experiments.study import (
    EQUAL_FORCE_FRACTION,
    _disturbance_section,
    max_home_payload,
    payload_mass,
    payload_weight_per_kg,
    run_study,
    verdict,
)

TOP_KEYS = {"robot", "preset", "quick", "plan", "payload", "borders", "tuning", "gains_used"}
TOP_KEYS |= {"disturbance", "lines", "verdict", "headline", "wall_s"}


def _robot_build(tmp_path_factory: pytest.TempPathFactory, robot: Robot) -> Path:
    """FMUs built for ``robot`` once per session (the folder tests/experiments/test_sweep_robot
    uses for the same robot, so that the two share a build)."""
    from sims.cosim.build import build_all, is_stale

    out = tmp_path_factory.getbasetemp() / f"robot-fmus-{robot_hash(robot)[:8]}"
    if not (out / "CdprPlant.fmu").is_file() or is_stale(out) or not built_for(robot, out):
        build_all(out, robot.source)
    return out


def _study(tmp_path_factory: pytest.TempPathFactory, name: str) -> dict[str, Any]:
    robot = shipped_robot(name)
    fmus = _robot_build(tmp_path_factory, robot)
    out = tmp_path_factory.mktemp(f"study_{name}")
    study = run_study(Settings(fmu_dir=fmus, robot=robot, progress=False), out, quick=True)
    return {"robot": robot, "fmus": fmus, "out": out, "study": study}


@pytest.fixture(scope="module")
def spatial7(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _study(tmp_path_factory, "spatial7")


@pytest.fixture(scope="module")
def planar(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _study(tmp_path_factory, "kntu_planar")


def _reported(case: dict[str, Any]) -> dict[str, Any]:
    """study.json as written, and the checks every study's report passes."""
    out, study = case["out"], case["study"]
    written = json.loads((out / "study.json").read_text())
    assert TOP_KEYS <= set(written), TOP_KEYS - set(written)
    assert written["headline"] == study["headline"]
    assert written["robot"]["m"] == case["robot"].m and written["robot"]["n"] == case["robot"].n
    report = (out / "report.md").read_text()
    assert written["verdict"]["statement"] in report
    assert case["robot"].name in written["verdict"]["statement"]
    for name in ("border.png", "lines.png"):
        assert (out / name).stat().st_size > 10_000, name
    return written


def _check_borders(robot: Robot, written: dict[str, Any]) -> None:
    """The borders are cdpr.workspace.line_search's along home -> each named point (the same
    call on the same numbers: equal to rounding, 1e-12 relative; the JSON keeps 17 digits)."""
    home = robot_home(robot)
    points = robot_points(robot)
    assert [b["point"] for b in written["borders"]] == [
        k for k, v in points.items() if np.linalg.norm(v[:3] - home[:3]) > 0
    ]
    for b in written["borders"]:
        target = points[b["point"]]
        d = line_search(robot, target[:3], "lp", "pulley", None, origin=home[:3])
        length = float(np.linalg.norm(target[:3] - home[:3]))
        assert b["line_mm"] == pytest.approx(length * 1e3, rel=1e-12)
        if d is None:
            assert b["border_mm"] is None and b["inside"]
        else:
            assert b["border_mm"] == pytest.approx(d * 1e3, rel=1e-12)
            assert b["inside"] == (d > length)


def _check_verdict(robot: Robot, written: dict[str, Any]) -> None:
    """The verdict is the one computed from the runs study.json reports, and its force-level
    counts follow from those runs' figures (recounted here from the lines' f_dev_mean and the
    points' mean forces, with the tolerance EQUAL_FORCE_FRACTION of the force range)."""
    v = written["verdict"]
    again = verdict(robot, written["disturbance"], written["lines"])
    assert json.loads(json.dumps(again)) == v
    tol = EQUAL_FORCE_FRACTION * (robot.f_max - robot.f_min)
    pairs = []
    for row in written["disturbance"]:
        ik, fcn = row["ik"], row["fcn"]
        if ik["ok"] and fcn["ok"]:
            for key in ("f_mean", "f_mean_w"):
                if key in ik:
                    pairs.append((abs(fcn[key] - robot.f_ref), abs(ik[key] - robot.f_ref)))
    for row in written["lines"]:
        ik, fcn = row["ik"], row["fcn"]
        if ik["ok"] and fcn["ok"]:
            pairs.append((fcn["f_dev_mean"], ik["f_dev_mean"]))
    f = v["force_level"]
    assert f["comparisons"] == len(pairs) > 0
    assert f["better"] == sum(a < b - tol for a, b in pairs)
    assert f["worse"] == sum(a > b + tol for a, b in pairs)
    for key in ("p", "force_level"):
        d = v[key]
        assert d["better"] + d["equal"] + d["worse"] == d["comparisons"]
        assert d["fcn_better"] == (
            d["better"] > d["worse"] and d["worst_excess"] <= _cap(robot, key)
        )
    # the statement's head follows the two booleans
    head = v["statement"].split(". ")[0]
    if v["p"]["fcn_better"] and v["force_level"]["fcn_better"]:
        assert "keeps p and the force level better" in head
    elif not v["p"]["fcn_better"] and not v["force_level"]["fcn_better"]:
        assert "does not keep p or the force level better" in head
    else:
        assert ", but not " in head


def _cap(robot: Robot, key: str) -> float:
    from sims.experiments.scenarios import P_SCALE

    span = robot.f_max - robot.f_min
    return P_SCALE * span if key == "p" else span


def _check_headline(robot: Robot, written: dict[str, Any]) -> None:
    """The headline is the disturbance table's p and |f_bar - f_ref| per point and controller."""
    assert list(written["headline"]) == [row["point"] for row in written["disturbance"]]
    for row in written["disturbance"]:
        for ctrl in ("ik", "fcn"):
            r, cell = row[ctrl], written["headline"][row["point"]][ctrl]
            if not r["ok"]:
                assert cell["p"] is None and cell["f_dev"] is None
                continue
            assert cell["p"] == r["p"]
            assert cell["f_dev"] == pytest.approx(abs(r["f_mean"] - robot.f_ref), rel=1e-12)


# --- the 7-cable spatial robot --------------------------------------------------------------


def test_spatial7_study_reports_the_method_on_the_robot(spatial7: dict[str, Any]) -> None:
    robot = spatial7["robot"]
    assert (robot.m, robot.n) == (7, 6)
    written = _reported(spatial7)
    _check_borders(robot, written)
    _check_verdict(robot, written)
    _check_headline(robot, written)
    # the payload: half the largest one home holds (the bisection's 1e-3 relative width)
    pm = written["payload"]
    assert not pm.get("skipped") and "half" in pm["source"]
    assert pm["mass_kg"] == pytest.approx(0.5 * max_home_payload(robot), rel=1e-9)
    assert (spatial7["out"] / "disturbance.png").is_file()
    assert written["preset"] == "none" and written["quick"]
    assert len(written["lines"]) == 4  # static and three speeds on the shortest line
    # --quick's line is the shortest (r2, inside the border); it ran with both controllers
    assert {row["point"] for row in written["lines"]} == {"r2"}
    assert all(row[c]["ok"] for row in written["lines"] for c in ("ik", "fcn"))
    for row in written["disturbance"]:
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            if r["ok"]:
                # the weight was placed: the "with" figures are there, and the platform moved
                assert r["mass"] == pm["mass_kg"] and r["dr_mm"] > 0
                assert 0 < r["f_mean_w"] < robot.f_max + 5
            else:  # a point the plant cannot hold lies beyond the border, and the row says so
                border = next(b for b in written["borders"] if b["point"] == row["point"])
                assert not border["inside"] and "outside the wrench-feasible" in r["note"]
    assert written["headline"]["r0"]["ik"]["p"] is not None  # home itself always runs


# --- the planar KNTU robot ------------------------------------------------------------------


def test_planar_study_skips_the_payload_with_its_reason(planar: dict[str, Any]) -> None:
    robot = planar["robot"]
    assert (robot.m, robot.n) == (4, 3)
    assert not np.any(payload_weight_per_kg(robot))  # gravity normal to the plane: exact zeros
    written = _reported(planar)
    _check_borders(robot, written)
    _check_verdict(robot, written)
    _check_headline(robot, written)
    pm = written["payload"]
    assert pm["mass_kg"] is None and pm["carried_by_plane"]
    assert "no component in the degrees of freedom x, y, theta" in pm["skipped"]
    report = (planar["out"] / "report.md").read_text()
    assert pm["skipped"] in report and "skipped" in report
    assert not (planar["out"] / "disturbance.png").exists()  # no payload: no Table 2 bars
    # each point is held without payload: its figures without, none "with"
    assert written["disturbance"]
    for row in written["disturbance"]:
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            assert r["ok"], r.get("error")
            assert "p_w" not in r and "f_mean_w" not in r and "mass" not in r
            assert written["headline"][row["point"]][ctrl]["p_w"] is None
            assert robot.f_min < r["f_mean"] < robot.f_max
    # the verdict compares only what ran: one hold per point, and the four line runs
    n_ok = sum(row["ik"]["ok"] and row["fcn"]["ok"] for row in written["disturbance"])
    n_lines = sum(row["ik"]["ok"] and row["fcn"]["ok"] for row in written["lines"])
    assert written["verdict"]["p"]["comparisons"] == n_ok + n_lines
    # the dynamic lines accelerate at the robot's own limit (its [trajectory] a_max: the
    # paper's 27 m/s^2 would ask more in-plane force than its four cables have)
    assert written["robot"]["a_max"] == robot.trajectory_a_max < 27.0
    # the static line's pose steps: each no faster than the fastest move at a_max over it
    # (bang-bang, 2 sqrt(step / a_max)); 1e-12 relative: the same arithmetic
    static = next(row for row in written["lines"] if row["speed"] == 0.0)
    line = next(b["line_mm"] for b in written["borders"] if b["point"] == static["point"])
    step_m = line * 1e-3 / (written["plan"]["n_poses"] - 1)
    t_move = 2.0 * np.sqrt(step_m / robot.trajectory_a_max)
    assert static["fcn"]["ramp_s"] == pytest.approx(max(0.1, t_move), rel=1e-12)


def test_planar_payload_given_is_carried_by_the_plane(planar: dict[str, Any]) -> None:
    """With a payload named (as ``[study] payload_mass`` would), the disturbance runs, and the
    plane carries the weight: the cable forces and the pose do not change."""
    robot = planar["robot"]
    named = robot.with_(extras={**robot.extras, "study": {"payload_mass": 2.0}})
    assert payload_mass(named) == (2.0, "the robot file's [study] payload_mass")
    s, _ = disturbance(
        "r0",
        "fcn",
        Settings(fmu_dir=planar["fmus"], robot=robot, progress=False),
        t_place=0.5,
        t_hold=1.0,
        t_after=0.1,
        mass=2.0,
    )
    # 2 kg weigh 19.6 N, all normal to the plane: a weight in the plane would change the mean
    # force by about that over the four cables (N); what is left is the solver's round-off on
    # 32.5 N forces of 68 kN/m cables (1e-9 N and below), 1e-6 N separates the two by decades
    assert abs(s["f_mean_w"] - s["f_mean"]) < 1e-6
    assert s["dr_mm"] < 1e-6
    # the report states what this run measured (the study's section on that run)
    study = {
        **planar["study"],
        "payload": {
            "mass_kg": 2.0,
            "source": "the robot file's [study] payload_mass",
            "weight_in_dof_N_per_kg": payload_weight_per_kg(robot).tolist(),
            "carried_by_plane": True,
        },
        "disturbance": [
            {"point": "r0", "ik": {"ok": False, "error": "not run"}, "fcn": {"ok": True, **s}}
        ],
    }
    text = "\n".join(_disturbance_section(study, False))
    assert "the plane carries the weight" in text
    assert f"changed by at most {abs(s['f_mean_w'] - s['f_mean']):.3g} N" in text
    assert f"moved at most {s['dr_mm']:.3g} mm" in text


def test_planar_disturbance_without_mass_is_one_line(capsys: pytest.CaptureFixture) -> None:
    path = str(shipped_robot("kntu_planar").source)
    code = main(["run", "disturbance", "--robot", path, "--position", "r1", "--controller", "fcn"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "--mass" in err, err
    assert "no component in the degrees of freedom" in err and "internal error" not in err
