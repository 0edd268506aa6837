"""``--robot FILE`` on run, workspace, tune, bench and ``cdpr-fcn study``: the robot's points,
limits and build; the Mini's preset and points refused on another robot before anything is built.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sims.cli import main

X2 = str(Path(__file__).parents[1] / "experiments" / "robots" / "mini_x2.toml")


def _one_line_error(capsys: pytest.CaptureFixture, *expected: str) -> str:
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.splitlines()
    for text in expected:
        assert text in line, line
    return line


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["run", "disturbance", "--position", "p1", "--controller", "ik", "--preset", "table2"],
            ("table2", "Mini's fitted anchor errors", "--preset none"),
        ),
        (
            ["run", "trajectory", "--target", "r1", "--speed", "1", "--controller", "fcn"],
            ("no point 'r1'", "home, p1, p2, p3"),
        ),
        (
            ["run", "trajectory", "--target", "home", "--speed", "1", "--controller", "fcn"],
            ("home pose",),
        ),
        (
            ["run", "trajectory", "--target", "p1", "--speed", "1", "--controller", "mpc"],
            ("MPC", "--controller ik or fcn"),
        ),
        (["study", "--preset", "table2", "--quick"], ("table2", "--preset none")),
    ],
)
def test_refused_on_another_robot_before_any_build(argv, expected, tmp_path, capsys) -> None:
    # --fmu-dir: an empty folder; a build would fill it
    fmus = tmp_path / "fmus"
    assert main([*argv, "--robot", X2, "--fmu-dir", str(fmus), "--json"]) == 2
    _one_line_error(capsys, *expected)
    assert not fmus.exists()


def test_position_must_be_a_name_or_three_coordinates(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "disturbance", "--position", "0.1,0.2", "--controller", "ik", "--robot", X2])
    assert exc.value.code == 2
    assert "x,y,z" in capsys.readouterr().err


def test_workspace_lines_through_the_robots_points(capsys, tmp_path) -> None:
    assert main(["workspace", "--robot", X2, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["line_end_mm"]) == {"p1", "p2", "p3"}
    assert "paper_mm" not in result and "r1" not in result  # the paper's are the Mini's
    # p2 = (0.36, 0, 0): the line along x; the doubled Mini's border there is beyond p2
    assert result["line_end_mm"]["p2"] == 360.0 and result["p2"] > 360.0
    assert main(["workspace", "--robot", X2]) == 0
    text = capsys.readouterr().out
    assert "from home" in text and "paper" not in text
    assert main(["workspace"]) == 0  # the Mini: the paper's values beside
    assert "(paper: 155 mm)" in capsys.readouterr().out


def test_study_quick_json_on_the_mini(built_fmus, tmp_path, capsys) -> None:
    out = tmp_path / "study"
    fmu_dir = str(built_fmus["CdprPlant"].parent)
    argv = ["study", "--quick", "--fmu-dir", fmu_dir, "--out", str(out), "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    study = json.loads((out / "study.json").read_text())
    assert result["headline"] == study["headline"] and set(result["headline"]) == {"r0", "r1"}
    report = (out / "report.md").read_text()
    assert result["statement"] in report and result["statement"].startswith("On IPAnema Mini")
    for point, cell in result["headline"].items():
        row = next(r for r in study["disturbance"] if r["point"] == point)
        for ctrl in ("ik", "fcn"):  # the headline is the runs' figures
            assert cell[ctrl]["p_w"] == row[ctrl]["p_w"]
            assert cell[ctrl]["f_dev"] == pytest.approx(abs(row[ctrl]["f_mean"] - 17.5))
    verdict = study["verdict"]
    assert result["fcn_keeps_p_better"] == verdict["p"]["fcn_better"]
    # the Mini with its Table 2 model errors: FCN's force level is closer to f_ref than IK's in
    # more comparisons than not (Table 2 and Figure 8 of the paper)
    assert verdict["force_level"]["better"] > verdict["force_level"]["worse"]
    assert result["borders_mm"]["r2"] == pytest.approx(279.8, abs=0.1)  # workspace's r2


def test_bench_robot_figures_and_reference(built_fmus, tmp_path) -> None:
    """bench --robot's figures for another 8-cable robot: the native FMU is built for it; the
    Python FMUs are the loop's with its file bound."""
    import shutil

    from cdpr import Robot, ipanema_mini
    from fcn_fmu.native import build_native_fmu
    from sims.experiments.bench import ROBOT_KEYS, run_robot_bench

    robot = Robot.from_file(X2)
    mini_dir = built_fmus["CdprPlant"].parent
    x2_dir = tmp_path / "x2"
    x2_dir.mkdir()
    for fmu in ("Trajectory", "FcnController", "CdprPlant"):
        shutil.copy(built_fmus[fmu], x2_dir)
    build_native_fmu(x2_dir, X2)
    result = run_robot_bench([(robot, x2_dir)], cycles=200, reference=(ipanema_mini(), mini_dir))
    (row,) = result["robots"]
    assert row["robot"] == "Mini x2 (test)" and result["reference"]["robot"] == "IPAnema Mini"
    for key in ROBOT_KEYS:
        assert result[key] == row[key] > 0
        assert row["ratio_to_reference"][key] == pytest.approx(
            row[key] / result["reference"][key],
            rel=1e-2,  # both rounded to 3 digits
        )
    with pytest.raises(ValueError, match="built for robot"):  # the Mini's native FMU: refused
        run_robot_bench([(robot, mini_dir)], cycles=10)


def test_build_refuses_a_robot_the_check_refuses(tmp_path, capsys) -> None:
    # home moved far outside the frame: not wrench-feasible, so no FMU is built
    home = "[home]\npose = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"
    text = Path(X2).read_text()
    assert home in text
    (tmp_path / "far.toml").write_text(text.replace(home, home.replace("[0.0", "[3.0", 1)))
    out = tmp_path / "fmus"
    assert main(["build", "--robot", str(tmp_path / "far.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "robot check: home.pose" in err and "no FMU built" in err
    assert not out.exists()


def test_check_reads_the_plant_tables_as_the_plant_does(tmp_path, capsys) -> None:
    # a misspelt drive gain would be refused by the plant at build time: the check says so
    path = tmp_path / "drive.toml"
    path.write_text(Path(X2).read_text() + "\n[drive]\nkpp = 3.0\n")
    assert main(["robot", "check", str(path), "--json"]) == 2
    res = json.loads(capsys.readouterr().out)
    (problem,) = [p for p in res["problems"] if p["severity"] == "error"]
    assert problem["field"] == "drive" and "kpp" in problem["message"] and not res["ok"]
