"""``cdpr-fcn study`` and the experiments on a robot other than the IPAnema Mini.

The non-Mini robot is ``robots/mini_x2.toml``: the Mini's geometry scaled by 2 with a 1 kg
platform and the force range 40-100 N (f_ref 70 N), and points named p1..p3, so that any place
that silently used the Mini's limits, f_ref, points or preset shows.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cdpr import Robot, ipanema_mini
from cdpr.forces import violation_p
from cdpr.workspace import feasible, workspace_report
from sims.experiments.scenarios import (
    P_SCALE,
    PAYLOAD_MASS,
    Settings,
    built_for,
    check_preset,
    disturbance,
    is_mini,
    pose_of,
    robot_fmu_dir,
    robot_parameters,
    robot_system,
)
from sims.experiments.study import (
    EQUAL_FORCE_FRACTION,
    border_lines,
    max_home_payload,
    payload_mass,
    run_study,
    tuning_step,
    verdict,
)

X2_FILE = Path(__file__).parent / "robots" / "mini_x2.toml"


@pytest.fixture(scope="module")
def x2() -> Robot:
    return Robot.from_file(X2_FILE)


# --- without FMUs ---------------------------------------------------------------------------


def test_presets_and_defaults_follow_the_robot(x2: Robot) -> None:
    assert Settings().preset == "table2"
    assert Settings(robot=x2).preset == "none"
    with pytest.raises(ValueError, match="table2.*IPAnema Mini.*Mini x2"):
        Settings(robot=x2, preset="table2")
    with pytest.raises(ValueError, match="use --preset none"):
        check_preset("table2", x2)
    check_preset("table2", Robot.from_file(ipanema_mini().source))  # the Mini's file: allowed
    assert is_mini(None) and not is_mini(x2)
    with pytest.raises(ValueError, match="payload mass"):
        disturbance("p1", "fcn", Settings(robot=x2))  # no payload of the Mini's on another robot


def test_points_by_name_or_coordinates(x2: Robot) -> None:
    assert np.array_equal(pose_of("p2", x2), [0.36, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.array_equal(pose_of((0.1, 0.2, 0.3), x2), [0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
    assert np.array_equal(pose_of("home", x2), np.zeros(6))
    with pytest.raises(ValueError, match="no point 'r1'.*home, p1, p2, p3"):
        pose_of("r1", x2)  # the Mini's names mean nothing on this robot
    assert np.allclose(pose_of("r1"), [0.18, 0.14, 0.1, 0, 0, 0])  # the Mini by default


def test_build_dir_and_loop_follow_the_robot(x2: Robot, tmp_path: Path) -> None:
    base = tmp_path / "fmus"
    assert robot_fmu_dir(None, base) == base == robot_fmu_dir(ipanema_mini(), base)
    d = robot_fmu_dir(x2, base)
    assert d.name.startswith("fmus-") and len(d.name) == len("fmus-") + 8
    edited = tmp_path / "x2b.toml"
    edited.write_text(X2_FILE.read_text().replace("f_ref = 70.0", "f_ref = 71.0"))
    assert robot_fmu_dir(Robot.from_file(edited), base) != d  # other content, other build
    p = robot_parameters(x2, "fcn")
    assert p["Controller.f_min"] == 40.0 and p["Controller.f_max"] == 100.0
    assert p["Controller.f_ref"] == 70.0 and p["Controller.k_c"] == x2.k_c
    assert Path(p["Plant.robot_file"]) == X2_FILE.resolve() == Path(p["Controller.robot_file"])
    assert robot_parameters(None, "fcn") == {}  # the Mini's runs bind nothing new
    # FMUs built for x2 (its file bundled as CdprPlant.fmu's resources/robot.toml) carry it as
    # start values: nothing bound; FMUs of the Mini's build: refused by built_for
    import zipfile

    for robot_file, name in ((X2_FILE, "x2"), (Path(ipanema_mini().source), "mini")):
        (tmp_path / name).mkdir()
        with zipfile.ZipFile(tmp_path / name / "CdprPlant.fmu", "w") as z:
            z.writestr("resources/robot.toml", robot_file.read_bytes())
    assert built_for(x2, tmp_path / "x2") and not built_for(x2, tmp_path / "mini")
    assert built_for(None, tmp_path / "mini") and not built_for(None, tmp_path / "x2")
    assert robot_parameters(x2, "fcn", tmp_path / "x2") == {}
    assert robot_parameters(x2, "fcn", tmp_path / "mini") == p
    with pytest.raises(ValueError, match="MPC"):
        robot_parameters(x2, "mpc")
    # a 12-cable loop: m-sized ports in the generated .ssd
    robot12 = x2.with_(
        a=np.vstack([x2.a, x2.a[:4] * 0.9]),
        b=np.vstack([x2.b, x2.b[:4]]),
        pulley_radius=np.r_[x2.pulley_radius, x2.pulley_radius[:4]],
        swivel_axis=np.vstack([x2.swivel_axis, x2.swivel_axis[:4]]),
    )
    ssd = robot_system(robot12, tmp_path).read_text()
    assert 'name="f[12]"' in ssd and 'name="f[13]"' not in ssd


def test_payload_is_half_the_largest_feasible_at_home(x2: Robot) -> None:
    m_max = max_home_payload(x2, rel_tol=1e-3)
    home = np.zeros(6)
    assert feasible(x2, home, mass=x2.mass + m_max)
    # the bracket is at most rel_tol * m_max wide: twice that above is infeasible
    assert not feasible(x2, home, mass=x2.mass + m_max * (1 + 2e-3))
    mass, source = payload_mass(x2)
    assert mass == pytest.approx(0.5 * m_max, rel=1e-12) and "half" in source
    assert payload_mass(ipanema_mini()) == (PAYLOAD_MASS, "the paper's weight (Section 4.3)")
    named = x2.with_(extras={**x2.extras, "study": {"payload_mass": 3.5}})
    assert payload_mass(named)[0] == 3.5
    with pytest.raises(ValueError, match="study.payload_mass"):
        payload_mass(x2.with_(extras={"study": {"payload_mass": -1}}))


def test_borders_are_the_workspace_lines(x2: Robot) -> None:
    mini = {b["point"]: b for b in border_lines(ipanema_mini())}
    report = workspace_report(ipanema_mini())
    assert set(mini) == {"r1", "r2", "r3"}  # r0 is home: no line
    for key in mini:  # the same line search as Figure 5's report (home = r0 on the Mini)
        assert round(mini[key]["border_mm"], 1) == report[key]
    rows = border_lines(x2)
    assert [b["point"] for b in rows] == ["p1", "p2", "p3"]
    # the doubled frame: each border is about twice the Mini's (the platform is 4x heavier
    # and the forces 4x larger, so the statics scale too; 15 % covers the pulleys' unscaled
    # 10 mm radius)
    for b, key in zip(rows, ("r1", "r2", "r3"), strict=True):
        assert b["border_mm"] == pytest.approx(2 * mini[key]["border_mm"], rel=0.15)


def test_tuning_step_is_the_papers_on_the_mini(x2: Robot) -> None:
    assert tuning_step(ipanema_mini()) == (15.0, 20.0)
    assert tuning_step(x2) == (60.0, 80.0)


def _run(ok: bool = True, **kw: float) -> dict:
    return {"ok": ok, **kw}


def test_verdict_is_computed_from_the_runs(x2: Robot) -> None:
    tol = EQUAL_FORCE_FRACTION * (x2.f_max - x2.f_min)
    dist = [
        {
            "point": "p1",
            "ik": _run(p=3.0, p_w=5.0, f_mean=60.0, f_mean_w=58.0),
            "fcn": _run(p=1.0, p_w=1.0, f_mean=70.0, f_mean_w=70.0 + tol / 2),
        }
    ]
    lines = [
        {
            "point": "p2",
            "speed": 1.0,
            "ik": _run(p_mean=1.0, f_dev_mean=0.5),
            "fcn": _run(p_mean=1.0, f_dev_mean=2.0),
        },
        {"point": "p2", "speed": 0.0, "ik": _run(False), "fcn": _run(p_mean=1.0, f_dev_mean=0)},
    ]
    v = verdict(x2, dist, lines)
    assert (v["p"]["better"], v["p"]["equal"], v["p"]["worse"]) == (2, 1, 0)
    assert (v["force_level"]["better"], v["force_level"]["worse"]) == (2, 1)
    assert v["p"]["fcn_better"] and v["force_level"]["fcn_better"]
    assert v["force_level"]["worst_where"] == "line to p2 at 1 m/s"
    assert v["statement"].startswith("On Mini x2 (test), FCN keeps p and the force level better")
    # the same runs with FCN's and IK's figures swapped: the statement turns
    swapped = [{**r, "ik": r["fcn"], "fcn": r["ik"]} for r in dist + lines[:1]]
    w = verdict(x2, swapped[:1], swapped[1:])
    assert not w["p"]["fcn_better"] and not w["force_level"]["fcn_better"]
    assert "does not keep p or the force level better" in w["statement"]


# --- co-simulation --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:
    return built_fmus["CdprPlant"].parent


def test_study_quick_on_the_mini(fmu_dir: Path, tmp_path: Path) -> None:
    study = run_study(Settings(fmu_dir=fmu_dir, progress=False), tmp_path, quick=True)
    report = (tmp_path / "report.md").read_text()
    assert study["verdict"]["statement"] in report
    for name in ("border.png", "disturbance.png", "lines.png", "disturbance_r0.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert json.loads((tmp_path / "study.json").read_text())["headline"] == study["headline"]
    assert study["preset"] == "table2" and study["payload"]["mass_kg"] == PAYLOAD_MASS
    assert list(study["headline"]) == ["r0", "r1"]  # --quick: the first two points
    # the tuning on the Mini's plant is the paper's procedure: within docs/tuning.md's 1.5 %
    # of the paper's K_p (the identification is to the sample; 3 % leaves the shorter step room)
    assert study["gains_used"] == "tuned"
    assert study["tuning"]["gains"]["K_p"] == pytest.approx(0.206, rel=0.03)
    # Table 2's claim at r0 (the table2 preset's model errors): FCN holds the force level
    # closer to f_ref than IK, with and without the weight
    r0 = study["headline"]["r0"]
    assert r0["fcn"]["f_dev"] < r0["ik"]["f_dev"] and r0["fcn"]["f_dev_w"] < r0["ik"]["f_dev_w"]
    v = study["verdict"]
    n_cmp = 2 * len(study["disturbance"]) + len(study["lines"])
    for key in ("p", "force_level"):
        assert v[key]["better"] + v[key]["equal"] + v[key]["worse"] == v[key]["comparisons"]
        assert v[key]["comparisons"] == n_cmp
    assert len(study["lines"]) == 4  # static and three speeds on the one --quick line


def test_study_quick_on_another_robot(x2: Robot, fmu_dir: Path, tmp_path: Path) -> None:
    """An 8-cable robot that is not the Mini, on the loop's FMUs with its file bound (the
    FMUs of its own build take the same values as start values)."""
    study = run_study(Settings(fmu_dir=fmu_dir, robot=x2, progress=False), tmp_path, quick=True)
    assert study["preset"] == "none"
    assert study["payload"]["mass_kg"] == pytest.approx(0.5 * max_home_payload(x2), rel=1e-9)
    assert list(study["headline"]) == ["p1", "p2"]
    mini = ipanema_mini()
    for row in study["disturbance"]:
        for ctrl in ("ik", "fcn"):
            r = row[ctrl]
            assert r["ok"], r.get("error")
            # p is Eq. 12 against this robot's limits: recomputed from the same mean forces
            # (the same arithmetic on the same numbers: equal to rounding, 1e-12)
            assert r["p"] == pytest.approx(
                violation_p(np.array(r["f_cables"]), 40.0, 100.0, P_SCALE), rel=1e-12
            )
            # forces of 40-100 N judged by the Mini's 10-25 N would give p >> 1
            assert violation_p(np.array(r["f_cables"]), mini.f_min, mini.f_max, P_SCALE) > 50
            cell = study["headline"][row["point"]][ctrl]
            assert cell["f_dev"] == pytest.approx(abs(r["f_mean"] - 70.0), rel=1e-12)
            # the plant ran the doubled robot: forces around its f_ref, not the Mini's 17.5 N
            assert 40.0 < r["f_mean"] < 100.0
    assert study["robot"]["name"] in study["verdict"]["statement"]
    assert "r0" not in (tmp_path / "report.md").read_text()  # no Mini point leaks in
