"""``cdpr-fcn build [--robot FILE] --out DIR``: every file under DIR (issue 21 item 6), and every
FMU generated for the robot and recording it (issue 20 item 2).

One build of the shipped 12-cable robot through the CLI, run from an empty working directory
inside an empty parent folder, so that a file written anywhere but DIR shows; the default
(Mini) build is the session's ``built_fmus``.
"""

from __future__ import annotations

import hashlib
import json
import re
import zipfile
from pathlib import Path

import pytest

from cdpr import IPANEMA_MINI_FILE, Robot
from cdpr.robot import ROBOT_FILES
from fcn_fmu.native.interface import built_for
from fmu_common.built_robot import BUILT_ROBOT_FILE
from sims.cli import main
from sims.cosim.build import SSP_FILE, record_robot
from sims.cosim.loops import FCN_LOOP_SSD, MPC_LOOP_SSD, robot_systems
from sims.cosim.ssp import SSD_NAME

ROBOT12 = ROBOT_FILES["spatial12"]
MODELS = ["Trajectory", "CdprPlant", "FcnController", "MpcController"]


def _files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def build12(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Path]:
    """(parent folder, the CLI's JSON, DIR) of ``build --robot spatial12 --out parent/DIR``."""
    import contextlib
    import io
    import os

    parent = tmp_path_factory.mktemp("out_means_out")
    cwd = parent / "cwd"
    cwd.mkdir()
    out = parent / "DIR"
    old = Path.cwd()
    buf = io.StringIO()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(buf):
            status = main(["build", "--out", str(out), "--robot", str(ROBOT12), "--json"])
    finally:
        os.chdir(old)
    assert status == 0
    return parent, json.loads(buf.getvalue()), out


def test_build_writes_nothing_outside_its_folder(build12: tuple[Path, dict, Path]) -> None:
    parent, result, out = build12
    written = {Path(f["file"]) for f in result["files"]}
    assert all(p.is_relative_to(out) for p in written), written
    assert _files(parent) == _files(out), "files outside --out: " + str(
        sorted(_files(parent) - _files(out))
    )
    assert written <= _files(out)
    assert out / SSP_FILE in written and (out / "CdprFcn.ssd") in written


def test_every_fmu_records_the_robot_it_was_built_for(build12: tuple[Path, dict, Path]) -> None:
    _, result, out = build12
    robot = Robot.from_file(ROBOT12)
    sha256 = hashlib.sha256(ROBOT12.read_bytes()).hexdigest()
    record = {"robot_name": robot.name, "robot_sha256": sha256, "m": "12", "n": "6"}
    fmus = [Path(f) for f in result["fmus"]]
    assert sorted(p.stem for p in fmus) == sorted([*MODELS, "FcnControllerNative"])
    for fmu in fmus:
        with zipfile.ZipFile(fmu) as zf:
            xml = zf.read("modelDescription.xml")
            if fmu.stem != "FcnControllerNative":  # the Python FMUs carry the robot file
                assert zf.read(f"resources/{BUILT_ROBOT_FILE}") == ROBOT12.read_bytes()
        assert built_for(xml) == record, fmu.name
        assert (
            f"built for robot {robot.name} (m = 12 cables, n = 6; robot file SHA-256 {sha256})"
            in (xml.decode())
        )
        sheet = (out / f"{fmu.stem}.md").read_text()
        assert re.search(
            rf"\| built for robot \| {re.escape(robot.name)} \(m = 12 .*{sha256}", sheet
        )


def test_the_loops_of_the_build_are_sized_for_the_robot(build12: tuple[Path, dict, Path]) -> None:
    _, _, out = build12
    fcn = (out / "CdprFcn.ssd").read_text()
    assert fcn == robot_systems(Robot.from_file(ROBOT12))["CdprFcn.ssd"]
    with zipfile.ZipFile(out / SSP_FILE) as zf:
        assert zf.read(SSD_NAME).decode() == fcn
    # 12 commands and 12 forces, each a connection; the Mini's table2 errors are not bound
    assert len(re.findall(r'startConnector="l_cmd\[\d+\]"', fcn)) == 12
    assert len(re.findall(r'endConnector="f\[\d+\]"', fcn)) == 12
    assert "table2" not in fcn and "K_p" not in fcn
    mpc = (out / "CdprMpc.ssd").read_text()
    assert len(re.findall(r'startConnector="f_cmd\[\d+\]"', mpc)) == 12 and "table2" not in mpc


def test_the_fmus_ports_are_sized_for_the_robot(build12: tuple[Path, dict, Path]) -> None:
    _, result, _ = build12
    sized = {"CdprPlant": ("f", "l_cmd"), "FcnController": ("f", "l_cmd", "alpha", "beta")}
    sized |= {"FcnControllerNative": sized["FcnController"], "MpcController": ("f", "f_cmd")}
    sizes = {"f": 12, "l_cmd": 12, "f_cmd": 12, "alpha": 6, "beta": 6}  # k = m - n = 6
    seen = set()
    for fmu in map(Path, result["fmus"]):
        with zipfile.ZipFile(fmu) as zf:
            xml = zf.read("modelDescription.xml").decode()
        for port in sized.get(fmu.stem, ()):
            assert len(re.findall(rf'name="{port}\[\d+\]"', xml)) == sizes[port], (fmu, port)
        # the pose stays spatial in every FMU (docs/robot-file.md)
        if "x_des[1]" in xml:
            assert len(re.findall(r'name="x_des\[\d+\]"', xml)) == 6, fmu
        seen.add(fmu.stem)
    assert set(sized) <= seen


def test_the_default_build_is_the_mini_and_its_loops_the_shipped_files(
    built_fmus: dict[str, Path],
) -> None:
    out = built_fmus["CdprPlant"].parent
    assert (out / "CdprFcn.ssd").read_bytes() == FCN_LOOP_SSD.read_bytes()
    assert (out / "CdprMpc.ssd").read_bytes() == MPC_LOOP_SSD.read_bytes()
    with zipfile.ZipFile(out / SSP_FILE) as zf:
        assert zf.read(SSD_NAME) == FCN_LOOP_SSD.read_bytes()
    sha256 = hashlib.sha256(IPANEMA_MINI_FILE.read_bytes()).hexdigest()
    for model in MODELS:
        with zipfile.ZipFile(built_fmus[model]) as zf:
            assert zf.read(f"resources/{BUILT_ROBOT_FILE}") == IPANEMA_MINI_FILE.read_bytes()
            record = built_for(zf.read("modelDescription.xml"))
        assert record == {"robot_name": "IPAnema Mini", "robot_sha256": sha256, "m": "8", "n": "6"}


def test_a_copy_of_the_mini_gets_the_mini_loops() -> None:
    """The paper's bindings belong to the Mini's values, not to its file name."""
    assert robot_systems(Robot.from_file(IPANEMA_MINI_FILE)) == {
        FCN_LOOP_SSD.name: FCN_LOOP_SSD.read_text(),
        MPC_LOOP_SSD.name: MPC_LOOP_SSD.read_text(),
    }


def test_record_robot_replaces_an_earlier_record(tmp_path: Path) -> None:
    xml = (
        b'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
        b'modelName="X" guid="{0}" description="a slave"><CoSimulation modelIdentifier="X"/>'
        b"<ModelVariables/><ModelStructure/></fmiModelDescription>"
    )
    once = record_robot(xml, IPANEMA_MINI_FILE)
    twice = record_robot(record_robot(xml, ROBOT12), IPANEMA_MINI_FILE)
    assert once == twice
    assert built_for(once)["robot_name"] == "IPAnema Mini"
    assert once.decode().count("built for robot") == 1
