"""``sims.cosim.ssp``: the archive's validation and what ``python -m sims.cosim.ssp`` reports."""

from __future__ import annotations

import zipfile
from pathlib import Path

from sims.cosim.build import SSP_FILE
from sims.cosim.ssp import SSD_NAME, main, validate_ssp


def test_the_built_archive_is_valid(built_fmus):
    archive = built_fmus["CdprPlant"].parent / SSP_FILE
    assert validate_ssp(archive) == []


def test_an_archive_without_its_fmus_or_ssd_is_invalid(built_fmus, tmp_path):
    archive = built_fmus["CdprPlant"].parent / SSP_FILE
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            if item.filename == "resources/CdprPlant.fmu":
                dst.writestr(item, b"not a zip")
            elif item.filename != "resources/Trajectory.fmu":
                dst.writestr(item, src.read(item.filename))
    assert validate_ssp(broken) == [
        "component source resources/Trajectory.fmu is not in the archive",
        "component source resources/CdprPlant.fmu is not an FMU (not a zip)",
    ]
    no_ssd = tmp_path / "no_ssd.ssp"
    with zipfile.ZipFile(no_ssd, "w") as z:
        z.writestr("other.txt", "x")
    (problem,) = validate_ssp(no_ssd)
    assert f"not an SSP archive with {SSD_NAME}" in problem


def test_main_reports_what_it_wrote_and_validated(built_fmus, tmp_path, capsys):
    out = tmp_path / "loop.ssp"
    assert main([str(out), "--pack", str(built_fmus["CdprPlant"].parent)]) == 0
    assert capsys.readouterr().err.splitlines() == [
        f"python -m sims.cosim.ssp: wrote {out}",
        f"python -m sims.cosim.ssp: {out}: valid (SSD schema (fmpy), fmpy read_ssd, every "
        "component's FMU in resources/: no problem)",
    ]
    assert validate_ssp(out) == []
    bad = tmp_path / "bad.ssp"
    bad.write_text("no zip")
    assert main([str(bad)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"python -m sims.cosim.ssp: error: {bad} is not valid")


def test_pack_names_a_missing_fmu(tmp_path, capsys):
    assert main([str(tmp_path / "x.ssp"), "--pack", str(tmp_path)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "needs Trajectory.fmu, which is not among the FMUs given" in line
    assert not Path(tmp_path / "x.ssp").exists()
