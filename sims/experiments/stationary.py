"""FCN's Table 2 cells predicted from the statics (:mod:`fcn_fmu.stationary`), and how they move
with where the weight sits: computing (``*_study``) and the report section (``*_section``).

The stationary state of the loop depends on the geometry, the wrench, f_ref, the force limits
and p_scale only, so the part of a Table 2 miss that the loop's dynamics or the model errors
cannot explain shows up here without a simulation. Section 4.3 does not say where on the
platform the 2.916 kg sat; the runs put its centre of mass on the platform's axis
(``payload_offset`` 0). The study moves it sideways within the platform's footprint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdpr import POSITIONS as XYZ
from cdpr.forces import P_SCALE_PAPER
from cdpr.kinematics import inverse_kinematics
from cdpr.robot import Robot
from fcn_fmu.stationary import stationary_forces

__all__ = [
    "stationary_cell",
    "stationary_cells",
    "placement_study",
    "stationary_section",
    "PLACEMENT_MM",
]

#: the payload's sideways offsets (x, y) of the study, mm; the platform spans
#: |x| <= 22 mm, |y| <= 40 mm (Table 1's b_i)
PLACEMENT_MM = (-20.0, -10.0, 0.0, 10.0, 20.0)


def stationary_cell(
    robot: Robot,
    position: str,
    mass: float,
    offset: np.ndarray | None = None,
    p_scale: float = P_SCALE_PAPER,
) -> tuple[float, float]:
    """(f̄ N, p) of FCN's stationary state at ``position`` (R = I) with ``mass`` kg at
    ``offset`` (m, platform frame) on the platform; the nominal robot is the plant."""
    x = np.concatenate([np.asarray(XYZ[position], dtype=float), np.zeros(3)])
    AT = inverse_kinematics(robot, x).AT
    g = robot.gravity_wrench(np.eye(3), mass, offset)
    s = stationary_forces(AT, g, robot.f_ref, robot.f_min, robot.f_max, p_scale)
    return s.f_mean, s.p


def stationary_cells(
    robot: Robot, mass: float, positions: tuple[str, ...]
) -> dict[str, dict[str, float]]:
    """Table 2's FCN cells predicted at each position: {position: {"f_mean", "p", "f_mean_w",
    "p_w"}} (the keys of the disturbance summary), without and with ``mass`` kg on the axis."""
    cells = {}
    for pos in positions:
        f0, p0 = stationary_cell(robot, pos, 0.0)
        fw, pw = stationary_cell(robot, pos, mass)
        cells[pos] = {"f_mean": f0, "p": p0, "f_mean_w": fw, "p_w": pw}
    return cells


def placement_study(
    robot: Robot,
    mass: float,
    paper: dict[str, tuple[float, float]],
    tol: dict[str, float],
    offsets_mm: tuple[float, ...] = PLACEMENT_MM,
) -> list[dict[str, Any]]:
    """For each sideways payload offset (dx, dy) of ``offsets_mm`` squared: the predicted
    f̄_w and p_w at each position of ``paper`` ({position: (f̄_w, p_w)}) and whether all lie
    within ``tol`` ({"f_mean_w": N, "p_w": 1}) of the paper's."""
    rows = []
    for dx in offsets_mm:
        for dy in offsets_mm:
            off = np.array([dx, dy, 0.0]) * 1e-3
            cells = {pos: stationary_cell(robot, pos, mass, off) for pos in paper}
            ok = all(
                abs(f - paper[pos][0]) <= tol["f_mean_w"] and abs(p - paper[pos][1]) <= tol["p_w"]
                for pos, (f, p) in cells.items()
            )
            rows.append({"dx_mm": dx, "dy_mm": dy, "cells": cells, "in_range": ok})
    return rows


def stationary_section(
    robot: Robot,
    mass: float,
    predicted: dict[str, dict[str, float]],
    fcn_runs: dict[str, dict[str, Any]],
    paper: dict[str, tuple[float, float, float, float]],
    tol: dict[str, float],
) -> list[str]:
    """report.md lines: FCN's f̄, f̄_w, p, p_w predicted from the statics (``predicted``:
    :func:`stationary_cells` for ``robot`` and ``mass``) beside the runs' (``fcn_runs``:
    position -> disturbance summary) and the paper's (position -> (f̄, f̄_w, p, p_w)), then the
    weight-placement study for the weighted cells."""
    lines = [
        "FCN's stationary state predicted from the statics alone (`fcn_fmu.stationary`: the "
        "forces in equilibrium closest to f_ref in the (p + 1)-norm, where Algorithm 2's α is "
        "zero; it does not depend on the gains, the loop dynamics or the length errors):",
        "",
        "| position | f̄ predicted / run / paper | f̄_w predicted / run / paper "
        "| p predicted / run | p_w predicted / run |",
        "|---|---|---|---|---|",
    ]
    worst = 0.0
    for pos, s in fcn_runs.items():
        c = predicted[pos]
        f0, p0, fw, pw = c["f_mean"], c["p"], c["f_mean_w"], c["p_w"]
        worst = max(worst, abs(f0 - s["f_mean"]), abs(fw - s["f_mean_w"]))
        pf = paper[pos]
        lines.append(
            f"| {pos} | {f0:.2f} / {s['f_mean']:.2f} / {pf[0]} | {fw:.2f} / {s['f_mean_w']:.2f} "
            f"/ {pf[1]} | {p0:.2f} / {s['p']:.2f} | {pw:.2f} / {s['p_w']:.2f} |"
        )
    lines += [
        "",
        f"Prediction and run agree within {worst:.2f} N (the runs' plant has the preset's "
        "anchor errors, the prediction the nominal robot; a limit cycle is averaged). So "
        "where FCN's f̄ misses the paper's, the gap is in the stationary state itself, which "
        "the geometry and the wrench set.",
        "",
    ]
    weighted = {pos: (paper[pos][1], paper[pos][3]) for pos in ("r1", "r2") if pos in paper}
    rows = placement_study(robot, mass, weighted, tol)
    lines += [
        f"Where the {mass:g} kg sits, which Section 4.3 does not give (the runs: on the "
        "platform's axis). Predicted f̄_w / p_w with its centre of mass moved sideways by "
        "(dx, dy); the platform spans |x| ≤ 22 mm, |y| ≤ 40 mm:",
        "",
        "| dx [mm] | dy [mm] | "
        + " | ".join(f"{pos}: f̄_w / p_w (paper {v[0]} / {v[1]})" for pos, v in weighted.items())
        + " | all within ±1 N / ±2 |",
        "|---|---|" + "---|" * len(weighted) + "---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['dx_mm']:g} | {row['dy_mm']:g} | "
            + " | ".join(f"{f:.2f} / {p:.2f}" for f, p in row["cells"].values())
            + f" | {'yes' if row['in_range'] else 'no'} |"
        )
    hits = [r for r in rows if r["in_range"]]
    centred = next(r for r in rows if r["dx_mm"] == 0.0 and r["dy_mm"] == 0.0)
    lines += [
        "",
        f"{len(hits)} of {len(rows)} placements put every weighted cell at r1 and r2 within "
        "range"
        + (
            ", the nearest to the axis at "
            + "({:g}, {:g}) mm".format(
                *min(((r["dx_mm"], r["dy_mm"]) for r in hits), key=lambda d: np.hypot(*d))
            )
            if hits
            else ""
        )
        + f"; on the axis they {'do' if centred['in_range'] else 'do not'}. These are "
        "predictions for a placement the paper does not report, not a fit: the runs keep "
        "the weight on the axis.",
        "",
    ]
    return lines
