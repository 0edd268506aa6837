"""The built Trajectory.fmu: validation, simulation with fmpy, isolation, coexistence."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from trajectory_fmu.profile import PointToPoint

R3 = [-0.140, 0.150, -0.035, 0.0, 0.0, 0.0]
OUTPUTS = [f"x_des[{i}]" for i in range(1, 7)] + ["s", "phase"]


@pytest.fixture(scope="module")
def trajectory_fmu(built_fmus: dict[str, Path]) -> Path:
    return built_fmus["Trajectory"]


def _start_values(x_start, x_goal, **scalars: float) -> dict[str, float]:
    values = {f"x_start[{i + 1}]": v for i, v in enumerate(x_start)}
    values |= {f"x_goal[{i + 1}]": v for i, v in enumerate(x_goal)}
    return values | scalars


def test_fmpy_validate_finds_no_problem(trajectory_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(trajectory_fmu)) == []
    cli = subprocess.run(
        [str(Path(sys.executable).parent / "fmpy"), "validate", str(trajectory_fmu)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert cli.returncode == 0 and "No problems found" in cli.stdout, cli.stdout + cli.stderr


def test_model_description(trajectory_fmu: Path) -> None:
    from fmpy import read_model_description

    md = read_model_description(str(trajectory_fmu))
    assert md.coSimulation.modelIdentifier == "Trajectory"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.variableNamingConvention == "structured"
    by_name = {v.name: v for v in md.modelVariables}
    assert {u.variable.name for u in md.outputs} == set(OUTPUTS)
    assert {u.variable.name for u in md.initialUnknowns} == set(OUTPUTS)
    phase = by_name["phase"]
    assert (phase.type, phase.causality, phase.variability) == ("Integer", "output", "discrete")
    assert float(by_name["a_max"].start) == 27.0
    assert (by_name["v_max"].causality, by_name["v_max"].variability) == ("parameter", "fixed")
    assert [by_name[f"x_goal[{i}]"].unit for i in range(1, 7)] == ["m"] * 3 + ["rad"] * 3
    assert by_name["a_max"].unit == "m/s2"


def test_simulation_matches_the_profile(trajectory_fmu: Path) -> None:
    from fmpy import simulate_fmu

    x_start = [0.01, 0.02, 0.03, 0.0, 0.05, -0.1]
    result = simulate_fmu(
        str(trajectory_fmu),
        start_time=0.0,
        stop_time=0.5,
        output_interval=0.001,
        start_values=_start_values(x_start, R3, v_max=1.0, t_start=0.05),
        output=OUTPUTS,
    )
    motion = PointToPoint(np.array(x_start), np.array(R3), v_max=1.0, a_max=27.0, t_start=0.05)
    for row in result:
        expected = motion.sample(float(row["time"]))
        np.testing.assert_allclose(
            [row[f"x_des[{i}]"] for i in range(1, 7)], expected.x, atol=1e-14
        )
        assert row["s"] == pytest.approx(expected.s, abs=1e-14)
        assert row["phase"] == expected.phase
    phases = list(result["phase"])
    assert sorted(set(phases)) == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal([result[-1][f"x_des[{i}]"] for i in range(1, 7)], R3)


def test_invalid_parameter_stops_the_simulation_with_a_message(
    trajectory_fmu: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException

    messages: list[tuple[int, str]] = []
    # The FMI shim (sims/cosim/shim.py) turns the glue's error state into fmi2Error, so fmpy raises.
    with pytest.raises(FMICallException) as info:
        simulate_fmu(
            str(trajectory_fmu),
            stop_time=0.1,
            start_values={"v_max": -1.0},
            debug_logging=True,  # pythonfmu forwards log messages only with logging on
            logger=lambda env, name, status, category, msg: messages.append((status, msg.decode())),
        )
    assert "fmi2ExitInitializationMode" in str(info.value) and info.value.status == 3
    errors = [m for status, m in messages if status == 3]
    assert (
        "fmi2ExitInitializationMode failed: ValueError: v_max must be finite and > 0" in errors[0]
    )
    # Without debug logging the error still reaches stderr.
    capfd.readouterr()
    with pytest.raises(FMICallException):
        simulate_fmu(str(trajectory_fmu), stop_time=0.1, start_values={"v_max": -1.0})
    assert "v_max must be finite and > 0, got -1.0" in capfd.readouterr().err


def test_state_restore_repeats_a_step(open_fmu, trajectory_fmu: Path) -> None:
    traj = open_fmu(trajectory_fmu)
    traj.fmu.setupExperiment(startTime=0.0)
    traj.fmu.enterInitializationMode()
    traj.set(v_max=0.5)
    traj.fmu.exitInitializationMode()
    traj.fmu.doStep(0.0, 0.1)
    state = traj.fmu.getFMUstate()
    traj.fmu.doStep(0.1, 0.05)
    first = traj.real("x_des[1]", "s")
    traj.fmu.doStep(0.15, 0.3)
    assert traj.real("x_des[1]", "s") != first
    traj.fmu.setFMUstate(state)
    traj.fmu.doStep(0.1, 0.05)
    assert traj.real("x_des[1]", "s") == first
    restored = traj.fmu.deSerializeFMUstate(traj.fmu.serializeFMUstate(state))
    traj.fmu.freeFMUstate(state)
    traj.fmu.doStep(0.15, 0.3)
    traj.fmu.setFMUstate(restored)
    traj.fmu.doStep(0.1, 0.05)
    assert traj.real("x_des[1]", "s") == first
    traj.fmu.freeFMUstate(restored)


def test_fmu_bundles_what_it_imports(trajectory_fmu: Path) -> None:
    names = set(zipfile.ZipFile(trajectory_fmu).namelist())
    for member in (
        "resources/trajectory_fmu_slave.py",
        "resources/slavemodule.txt",
        "resources/fmu_common/__init__.py",
        "resources/fmu_common/slave.py",
        "resources/trajectory_fmu/__init__.py",
        "resources/trajectory_fmu/profile.py",
        "resources/pythonfmu/fmi2slave.py",
        "binaries/linux64/Trajectory.so",
    ):
        assert member in names
    assert "resources/trajectory_fmu/trajectory_fmu_slave.py" not in names  # script only once
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)


# Runs in a fresh interpreter that cannot import the project: the editable-install finder is
# removed and project folders are dropped from sys.path, which is checked before loading. The
# project's packages and pythonfmu must then come from the FMU's resources folder.
_ISOLATED = r"""
import importlib.util, json, sys
import os
root = sys.argv[1]
sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
# a folder of the project, not merely a name sharing its prefix (a venv at root + "-venv")
sys.path[:] = [
    p for p in sys.path if p not in ("", ".") and p != root and not p.startswith(root + os.sep)
]
project = ("cdpr", "fmu_common", "trajectory_fmu", "sims")
hidden = {m: importlib.util.find_spec(m) is None for m in project}
from fmpy import extract, simulate_fmu
unzip = extract(sys.argv[2], unzipdir=sys.argv[3])
result = simulate_fmu(unzip, stop_time=0.4, output_interval=0.1, output=["x_des[1]", "phase"])
# the FMU's packages live in its module set (fmu_common.module_sets), not in sys.modules
(ms,) = sys.modules["cdpr_fcn_module_sets"]._SETS.values()
print(json.dumps({
    "hidden": hidden,
    "loaded_from": {
        **{m: ms.modules[m].__file__ for m in ("fmu_common", "trajectory_fmu", "cdpr")},
        "pythonfmu": sys.modules["pythonfmu"].__file__,
    },
    "x1": [float(v) for v in result["x_des[1]"]],
    "phase": [int(v) for v in result["phase"]],
}))
"""


def test_fmu_runs_where_the_project_is_not_importable(trajectory_fmu: Path, tmp_path: Path) -> None:
    from sims.cosim.build import PROJECT_ROOT

    unzip = tmp_path / "unzipped"
    proc = subprocess.run(
        [sys.executable, "-I", "-c", _ISOLATED, str(PROJECT_ROOT), str(trajectory_fmu), str(unzip)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert all(out["hidden"].values()), out["hidden"]
    for path in out["loaded_from"].values():
        assert Path(path).resolve().is_relative_to(unzip.resolve() / "resources")
    motion = PointToPoint(np.zeros(6), np.array(R3), v_max=1.0)
    assert out["x1"] == pytest.approx([motion.pose(t)[0] for t in (0, 0.1, 0.2, 0.3, 0.4)])
    assert out["phase"][0] == 1 and out["phase"][-1] == 4


def test_two_different_pythonfmu_fmus_in_one_process(
    open_fmu, trajectory_fmu: Path, glue_probe_fmu: Path
) -> None:
    traj, probe = open_fmu(trajectory_fmu, "traj"), open_fmu(glue_probe_fmu, "probe")
    for inst in (traj, probe):
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
    motion = PointToPoint(np.zeros(6), np.array(R3), v_max=1.0)
    t, h = 0.0, 0.01
    for _ in range(30):
        probe.set(u=traj.real("s")[0])  # wire one into the other
        traj.fmu.doStep(t, h)
        probe.fmu.doStep(t, h)
        t += h
        assert traj.real("x_des[2]")[0] == pytest.approx(motion.pose(t)[1], abs=1e-15)
    assert probe.fmu.getInteger([probe.vr["samples"]]) == [30]
    assert traj.errors() == [] and probe.errors() == []
