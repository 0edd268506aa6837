"""``cdpr-fcn robot check`` and ``cdpr-fcn robot import-caspr``."""

import json
from pathlib import Path

import numpy as np
import pytest

from cdpr import IPANEMA_MINI_FILE, ROBOT_FILES, Robot
from sims.cli import main

FIXTURES = Path(__file__).parents[1] / "cdpr" / "caspr"
JSON_KEYS = {
    "m",
    "n",
    "nullspace_dim",
    "home",
    "lengths",
    "wrench_feasible",
    "f_ik",
    "f_fcn",
    "problems",
}


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_check_shipped_robot_json(name, capsys):
    assert main(["robot", "check", str(ROBOT_FILES[name]), "--json"]) == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    assert JSON_KEYS <= set(res) and res["problems"] == [] and captured.err == ""
    robot = Robot.from_file(ROBOT_FILES[name])
    assert (res["m"], res["n"], res["nullspace_dim"]) == (robot.m, robot.n, robot.m - robot.n)
    assert res["wrench_feasible"] is True and len(res["lengths"]) == robot.m
    # FCN's stationary forces balance the weight at home like the IK pretension does, and lie
    # within the limits (home is wrench-feasible); tolerance: the stationary solver's rounding
    f_fcn = np.array(res["f_fcn"])
    assert np.all(f_fcn >= robot.f_min - 1e-9) and np.all(f_fcn <= robot.f_max + 1e-9)
    assert np.array(res["f_ik"]).shape == (robot.m,)


def test_check_text(capsys):
    assert main(["robot", "check", str(IPANEMA_MINI_FILE)]) == 0
    out = capsys.readouterr().out
    assert "m = 8 cables, n = 6 DoF (spatial), nullspace dimension m - n = 2" in out
    assert "wrench-feasible at home: yes" in out and "no problems" in out


def test_check_errors_one_line_each(tmp_path, capsys):
    text = IPANEMA_MINI_FILE.read_text()
    text = text.replace("mass = 0.25 ", "mass = 20.0 ", 1)  # too heavy for 25 N cables
    text = text.replace("a = [-0.5000, -0.3780, 0.447]", "a = [0.5000, -0.3775, 0.447]", 1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["robot", "check", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    fields = {p["field"] for p in res["problems"] if p["severity"] == "error"}
    assert {"cable[2].a", "home.pose"} <= fields
    lines = captured.err.splitlines()
    assert len(lines) == len(res["problems"])
    assert all(ln.startswith("cdpr-fcn robot check: error: ") for ln in lines)
    assert any("cable[2].a: coincides with cable[1].a" in ln for ln in lines)


def test_check_unloadable_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad_f_ref.toml"
    text = IPANEMA_MINI_FILE.read_text()
    assert "f_ref = 17.5 " in text
    path.write_text(text.replace("f_ref = 17.5 ", "f_ref = 30.0 ", 1))
    assert main(["robot", "check", str(path)]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith("cdpr-fcn robot check: error: ") and "'cables.f_ref'" in line
    assert captured.out == ""


@pytest.mark.parametrize("name", ["IPAnema_1", "IPAnema_2", "CoGiRo", "KNTU_planar"])
def test_import_caspr_then_check(name, tmp_path, capsys):
    out = tmp_path / f"{name}.toml"
    bodies, cables = FIXTURES / f"{name}_bodies.xml", FIXTURES / f"{name}_cables.xml"
    argv = ["robot", "import-caspr", str(bodies), str(cables), "--out", str(out), "--json"]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["out"] == str(out) and res["check"]["ok"]
    assert main(["robot", "check", str(out), "--json"]) == 0
    check = json.loads(capsys.readouterr().out)
    assert check["m"] == res["m"] and check["wrench_feasible"]


def test_import_caspr_prints_the_file(capsys):
    bodies, cables = FIXTURES / "IPAnema_2_bodies.xml", FIXTURES / "IPAnema_2_cables.xml"
    assert main(["robot", "import-caspr", str(bodies), str(cables)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# IPAnema 2 (Fraunhofer IPA): m = 8 cables") and "[[cable]]" in out


def test_import_caspr_refusal_is_one_line(capsys):
    bodies, cables = FIXTURES / "IPAnema_1_bodies.xml", FIXTURES / "IPAnema_1_cables.xml"
    argv = ["robot", "import-caspr", str(bodies), str(cables), "--cable-set", "IROS_CASPR_2016"]
    assert main(argv) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith("cdpr-fcn robot import-caspr: error: ")
    assert '<cable_ideal name="cable 6">' in line and captured.out == ""


def test_help(capsys):
    for argv in (["robot", "--help"], ["robot", "check", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    assert "usage: cdpr-fcn robot check" in capsys.readouterr().out
