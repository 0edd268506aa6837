"""The report's stationary-state section (sims.experiments.stationary)."""

from __future__ import annotations

import numpy as np
import pytest

from sims.experiments.scenarios import NOMINAL
from sims.experiments.stationary import (
    placement_study,
    stationary_cell,
    stationary_cells,
    stationary_section,
)

PAPER_W = {"r1": (15.47, 15.87), "r2": (17.1, 5.36)}


def test_payload_on_the_axis_is_the_study_centre_and_moves_the_cells_off_it() -> None:
    rows = placement_study(NOMINAL, 2.916, PAPER_W, {"f_mean_w": 1.0, "p_w": 2.0}, (-10.0, 0.0))
    centre = next(r for r in rows if r["dx_mm"] == 0.0 and r["dy_mm"] == 0.0)
    assert centre["cells"]["r1"] == pytest.approx(stationary_cell(NOMINAL, "r1", 2.916))
    off = next(r for r in rows if r["dx_mm"] == -10.0 and r["dy_mm"] == 0.0)
    assert abs(off["cells"]["r1"][0] - centre["cells"]["r1"][0]) > 0.1  # N


@pytest.mark.parametrize(("tol", "expected"), [(100.0, True), (0.0, False)])
def test_in_range_follows_the_tolerance(tol: float, expected: bool) -> None:
    rows = placement_study(NOMINAL, 2.916, PAPER_W, {"f_mean_w": tol, "p_w": tol}, (0.0,))
    assert [r["in_range"] for r in rows] == [expected]


def test_section_puts_prediction_beside_the_run() -> None:
    f0, p0 = stationary_cell(NOMINAL, "r1", 0.0)
    fw, pw = stationary_cell(NOMINAL, "r1", 2.916)
    runs = {"r1": {"f_mean": f0 + 0.25, "f_mean_w": fw, "p": p0, "p_w": pw}}
    text = "\n".join(
        stationary_section(
            NOMINAL,
            2.916,
            stationary_cells(NOMINAL, 2.916, ("r1",)),
            runs,
            {"r1": (14.76, 15.47, 6.1, 15.87)},
            {"f_mean_w": 1.0, "p_w": 2.0},
        )
    )
    assert f"| r1 | {f0:.2f} / {f0 + 0.25:.2f} / 14.76 |" in text
    assert "agree within 0.25 N" in text
    n_rows = text.count("\n| -") + text.count("\n| 0 |") + text.count("\n| 10 |")
    assert n_rows + text.count("\n| 20 |") == 25
    assert np.isfinite(fw)
