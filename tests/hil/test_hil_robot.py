"""Hardware-in-the-loop for a robot other than the IPAnema Mini.

- The wire interface names the robot an FMU was built for (``robot SHA256 NAME``, any robot but
  the Mini): the text and hash change with it, and it parses back.
- The shipped 12-cable ``spatial12`` (its FMUs built once per session): its native controller
  behind a socket FMU that has its 12 ``l_cmd`` outputs, records its robot, and gives the FMU's
  own outputs bit for bit; a socket FMU of another 12-cable robot file is refused by that peer
  (INTERFACE_MISMATCH naming the robots).
- Its closed loop with the plant served by ``cdpr-fcn hil serve --robot FILE --component
  Plant`` (a 12-cable socket FMU): the same trajectory run, bit for bit, as the plant
  in-process.
- ``hil serve --robot FILE --fmu OTHER.fmu`` (an FMU of another robot) is refused in one line.
"""

from __future__ import annotations

import json
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cdpr import Robot, ipanema_mini, shipped_robot
from sims.cli import main
from sims.experiments.scenarios import Settings, built_for, robot_hash, trajectory
from sims.hil import protocol as P
from sims.hil.build import build_socket_fmu
from sims.hil.interface import describe_fmu, fmu_robot, wire_robot

PROJECT_ROOT = Path(__file__).resolve().parents[2]
X2_FILE = PROJECT_ROOT / "tests" / "experiments" / "robots" / "mini_x2.toml"
TWELVE_FILE = Path(shipped_robot("spatial12").source)


def _serve(*args: str) -> tuple[subprocess.Popen, dict]:
    """``cdpr-fcn hil serve ARGS --port 0 --json`` in a subprocess: (process, its JSON line)."""
    cmd = [sys.executable, "-m", "sims.cli", "hil", "serve", *args, "--port", "0", "--json"]
    proc = subprocess.Popen(
        cmd, cwd=str(PROJECT_ROOT), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    ready, _, _ = select.select([proc.stdout], [], [], 60.0)
    if not ready:
        proc.kill()
        proc.wait()
        raise RuntimeError("hil serve did not report its address within 60 s")
    return proc, json.loads(proc.stdout.readline())


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def twelve_fmus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FMUs built for spatial12 once per session (a directory other test modules may share)."""
    from sims.cosim.build import build_all, is_stale

    robot = Robot.from_file(TWELVE_FILE)
    out = tmp_path_factory.getbasetemp() / f"robot-fmus-{robot_hash(robot)[:8]}"
    if not (out / "CdprPlant.fmu").is_file() or is_stale(out) or not built_for(robot, out):
        build_all(out, TWELVE_FILE)
    return out


@pytest.fixture(scope="module")
def native12(tmp_path_factory: pytest.TempPathFactory, twelve_fmus: Path) -> dict[str, Path]:
    """spatial12's FcnControllerNative.fmu and its socket FMU; and the same for a copy of the
    robot file under another name (same m, another robot)."""
    from fcn_fmu.native import build_native_fmu

    out = tmp_path_factory.mktemp("native12")
    other = out / "other12.toml"
    other.write_text(TWELVE_FILE.read_text().replace('name = "', 'name = "Other ', 1))
    native = twelve_fmus / "FcnControllerNative.fmu"
    fmus = {"spatial12": native, "spatial12_socket": build_socket_fmu(native, out / "spatial12")}
    native_other = build_native_fmu(out / "other12", other)
    fmus["other12"] = native_other
    fmus["other12_socket"] = build_socket_fmu(native_other, out / "other12")
    return fmus


# --- the interface ------------------------------------------------------------------------------


def test_the_interface_names_a_robot_other_than_the_mini() -> None:
    variables = [
        P.InterfaceVariable("input", "Real", "f[1]", "N"),
        P.InterfaceVariable("output", "Real", "l_cmd[1]", "m"),
    ]
    token = f"{'ab' * 32} Spatial_12"
    plain = P.Interface.from_variables(variables)
    named = P.Interface.from_variables(variables, token)
    assert named.text.split("\n")[:2] == ["cdpr-hil-interface 1", f"robot {token}"]
    assert plain.hash != named.hash
    assert P.Interface.from_text(named.text) == named
    assert P.Interface.from_text(plain.text) == plain
    with pytest.raises(P.ProtocolError, match="bad robot line"):
        P.Interface.from_text(named.text.replace(token, "ab"))
    with pytest.raises(ValueError, match="SHA256 NAME"):
        P.Interface.from_variables(variables, "a b c")
    mini_sha = robot_hash(ipanema_mini())
    assert wire_robot(None) is None
    assert wire_robot({"name": "IPAnema Mini", "sha256": mini_sha, "m": 8, "n": 6}) is None
    assert wire_robot({"name": "Big one", "sha256": "cd" * 32, "m": 8, "n": 6}) == (
        f"{'cd' * 32} Big_one"
    )


# --- a 12-cable controller behind a socket ------------------------------------------------------


def test_twelve_cable_controller_behind_a_socket(native12: dict[str, Path]) -> None:
    from fmpy import read_model_description, simulate_fmu

    twelve = shipped_robot("spatial12")
    native, socket_fmu = native12["spatial12"], native12["spatial12_socket"]
    md = read_model_description(str(socket_fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert [n for n in outputs if n.startswith("l_cmd[")] == [f"l_cmd[{i}]" for i in range(1, 13)]
    record = fmu_robot(socket_fmu)
    assert record == {"name": twelve.name, "sha256": robot_hash(twelve), "m": 12, "n": 6}
    desc = describe_fmu(native)
    assert desc["interface_text"].split("\n")[1] == f"robot {wire_robot(record)}"

    proc, info = _serve("--fmu", str(native))
    try:
        assert info["interface_hash"] == desc["interface_hash"]
        kw = {"stop_time": 0.02, "step_size": 1e-3, "output_interval": 1e-3}
        alone = simulate_fmu(str(native), **kw)
        remote = simulate_fmu(str(socket_fmu), start_values={"port": info["port"]}, **kw)
        assert len(alone) == len(remote) == 21
        for name in alone.dtype.names:  # the peer runs the same FMU: bit for bit
            assert np.array_equal(alone[name], remote[name]), name
    finally:
        _stop(proc)


def test_a_socket_fmu_of_another_robot_is_refused_naming_it(native12: dict[str, Path]) -> None:
    """The same refusal, read from the master's log (fmpy's exception carries no message)."""
    from fmpy import simulate_fmu

    messages: list[str] = []

    def logger(component, instanceName, status, category, message):  # noqa: ANN001, N803
        messages.append(message.decode(errors="replace"))

    proc, info = _serve("--fmu", str(native12["spatial12"]))
    try:
        with pytest.raises(Exception):  # noqa: B017 (fmpy raises a bare Exception)
            simulate_fmu(
                str(native12["other12_socket"]),
                start_values={"port": info["port"]},
                stop_time=0.01,
                step_size=1e-3,
                logger=logger,
                debug_logging=True,
            )
        assert proc.poll() is None  # the peer survives the refusal
    finally:
        _stop(proc)
    log = " ".join(messages)
    assert "INTERFACE_MISMATCH" in log, log
    assert "robot" in log and "Other_Spatial_12" in log, log


# --- the closed loop with the plant at the peer -------------------------------------------------


@pytest.fixture
def plant_peer(twelve_fmus: Path) -> Iterator[dict]:
    args = ("--robot", str(TWELVE_FILE), "--component", "Plant", "--fmu-dir", str(twelve_fmus))
    proc, info = _serve(*args)
    try:
        yield info
    finally:
        _stop(proc)


def test_the_robots_plant_at_a_peer_runs_the_same_loop(twelve_fmus: Path, plant_peer: dict) -> None:
    twelve = Robot.from_file(TWELVE_FILE)
    assert (plant_peer["robot"], plant_peer["m"]) == (twelve.name, twelve.m)
    assert Path(plant_peer["fmu"]) == (twelve_fmus / "CdprPlant.fmu").resolve()
    kw = {"t_start": 0.1, "t_after": 0.1}
    here = Settings(fmu_dir=twelve_fmus, robot=twelve, progress=False)
    local, res_local = trajectory("r1", 0.5, "fcn", here, **kw)
    there = Settings(
        fmu_dir=twelve_fmus, robot=twelve, progress=False, remote={"Plant": plant_peer["url"]}
    )
    remote, res_remote = trajectory("r1", 0.5, "fcn", there, **kw)
    # the socket FMU mirrors the robot's plant (12 cables) and records its robot
    sock = twelve_fmus / "CdprPlantSocket.fmu"
    assert fmu_robot(sock) == {"name": twelve.name, "sha256": robot_hash(twelve), "m": 12, "n": 6}
    names = [n for n in res_remote.names if n.startswith("Plant.f[")]
    assert names == [f"Plant.f[{i}]" for i in range(1, 13)]
    for name in [*names, "Plant.r[1]", "Controller.alpha_norm"]:  # lockstep: bit for bit
        assert np.array_equal(res_local[name], res_remote[name]), name
    same = ("f_dev_mean", "p_mean", "p_max", "pos_err_max_mm")
    assert {k: remote[k] for k in same} == {k: local[k] for k in same}


def test_serve_refuses_an_fmu_of_another_robot(native12: dict[str, Path], capsys) -> None:
    args = ["hil", "serve", "--robot", str(X2_FILE), "--fmu", str(native12["spatial12"])]
    code = main([*args, "--port", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0, err
    assert "built for robot 'Spatial 12" in err and "Mini x2" in err, err


def test_an_unknown_component_is_refused_before_building(tmp_path: Path, capsys) -> None:
    fmus = tmp_path / "fmus"
    args = ["hil", "serve", "--robot", str(TWELVE_FILE), "--component", "Winch"]
    code = main([*args, "--fmu-dir", str(fmus), "--port", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "'Winch'" in err and "Controller, Plant, Trajectory" in err, err
    assert not fmus.exists()


def test_build_socket_for_the_robots_component(twelve_fmus: Path, tmp_path: Path, capsys) -> None:
    args = ["build-socket", "--robot", str(TWELVE_FILE), "--component", "Controller"]
    assert main([*args, "--fmu-dir", str(twelve_fmus), "--out", str(tmp_path), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    twelve = Robot.from_file(TWELVE_FILE)
    assert Path(result["fmu"]) == tmp_path / "FcnControllerSocket.fmu"
    assert Path(result["like"]) == twelve_fmus / "FcnController.fmu"
    assert result["robot"] == {"name": twelve.name, "sha256": robot_hash(twelve), "m": 12, "n": 6}
    lines = result["interface_text"].split("\n")
    assert lines[1] == f"robot {robot_hash(twelve)} {'_'.join(twelve.name.split())}"
    assert sum(line.startswith("output Real l_cmd[") for line in lines) == 12
    assert fmu_robot(result["fmu"]) == result["robot"]
