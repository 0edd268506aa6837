"""``cdpr-fcn run faults`` (sims.experiments.faults): the injected faults through the whole
co-simulation (Trajectory, FCN/IK controller, CdprPlant with its fault parameters)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sims.cli import main
from sims.experiments.faults import DETECT_S, FAULTS, faults_table, run_faults
from sims.experiments.scenarios import Settings, trajectory

#: the keys the issue names for each row of the JSON
KEYS = {
    "fault",
    "position",
    "detected",
    "detect_s",
    "f_max",
    "f_max_ik",
    "disp_mm",
    "disp_ik_mm",
    "fell_back",
    "recovered",
}


@pytest.fixture(scope="module")
def settings(built_fmus: dict[str, Path]) -> Settings:
    return Settings(fmu_dir=built_fmus["CdprPlant"].parent, progress=False)


@pytest.fixture(scope="module")
def rows(settings: Settings) -> list[dict]:
    return run_faults(settings, positions=("r0",), faults=("dead", "saturate", "break"))["faults"]


def test_rows_have_the_issue_keys(rows):
    assert [r["fault"] for r in rows] == ["dead", "saturate", "break"]
    for r in rows:
        assert KEYS <= set(r), KEYS - set(r)
        assert r["position"] == "r0" and r["cable"] == 1


@pytest.mark.parametrize("name", ["dead", "saturate"])
def test_a_sensor_fault_is_detected_fallen_back_from_and_recovered(rows, name):
    r = next(r for r in rows if r["fault"] == name)
    assert r["detected"] and 0.0 < r["detect_s"] <= DETECT_S
    assert r["fell_back"] and r["recovered"]
    # the reaction holds the platform where it was and the forces near IK's
    assert r["disp_mm"] <= r["disp_ik_mm"] + 0.5
    assert r["f_max"] <= r["f_max_ik"] + 2.0
    assert r["dl_step_mm"] <= r["dl_step_max_mm"] * (1 + 1e-9)
    assert r["met"]


def test_a_broken_cable_is_reported_as_it_ran(rows):
    """Not a sensor fault: it does not heal (recovered None); the platform falls under either
    controller (the Mini has no equilibrium on 7 of its 8 cables at r0), and the row says so."""
    r = next(r for r in rows if r["fault"] == "break")
    assert r["recovered"] is None and r["fault_s"] is None
    assert r["disp_ik_mm"] > 10.0 and r["disp_mm"] > 10.0
    assert r["targets"]["detect"] and r["targets"]["recovery"]  # not asked of a break


def test_table_has_a_row_per_fault(rows):
    table = faults_table({"faults": rows})
    lines = table.splitlines()
    assert len(lines) == 2 + len(rows)
    assert lines[2].startswith("| dead | r0 |") and lines[-1].startswith("| break | r0 |")


def test_fault_free_fast_trajectory_raises_no_alarm(settings):
    """Zero false alarms at 1 m/s (Section 4.4's fastest run), and no limit acts."""
    _, res = trajectory("r1", 1.0, "fcn", settings)
    assert np.count_nonzero(res["Controller.fault"]) == 0
    assert np.count_nonzero(res["Controller.limited"]) == 0
    assert np.all(res["Controller.fcn_active"] == 1)


def test_bad_arguments_name_what_is_wrong(settings):
    with pytest.raises(ValueError, match="cable must be 1..8"):
        run_faults(settings, cable=9)
    with pytest.raises(ValueError, match="unknown fault"):
        run_faults(settings, faults=("gremlin",))


def test_cli_json_is_a_faults_list(settings, capsys):
    code = main(
        [
            "run",
            "faults",
            "--fault",
            "offset",
            "--position",
            "r0",
            "--fmu-dir",
            str(settings.fmu_dir),
            "--json",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result) == ["faults"]
    (row,) = result["faults"]
    assert row["fault"] == "offset" and KEYS <= set(row)
    assert "offset" in FAULTS
