"""report.md: the tables carry the paper's numbers beside this run's, the claims are counted, and
every verdict follows the numbers (flipping the data flips it)."""

from pathlib import Path

import numpy as np
import pytest

from sims.experiments.report import (
    PAPER_TABLE2,
    POSITIONS,
    SPEEDS,
    TARGETS,
    _limits_hit,
    eq13_nullspace_gain,
    write_report,
)
from sims.experiments.scenarios import NOMINAL, Settings
from sims.experiments.stationary import stationary_cell

# the drives' torque limit as a cable force (robot file: winch.torque_limit / winch.radius), N
F_TORQUE = NOMINAL.torque_limit / NOMINAL.winch_radius

F_WITHIN = [17.0, 18.0, 17.5, 17.2, 16.9, 18.1, 17.4, 17.9]  # all within [10, 25] N


def _table2(fcn_better: bool, *, paper_like: bool = False) -> dict:
    """Disturbance summaries; ``paper_like``: FCN's r1/r2 cells are the paper's (targets met)."""
    out = {}
    for pos in POSITIONS:
        for ctrl in ("ik", "fcn"):
            good = (ctrl == "fcn") == fcn_better
            s = {
                "f_mean": 17.4 if good else 15.0,
                "f_mean_w": 17.6 if good else 20.0,
                "p": 1.0,
                "p_w": 1.0,
                "dr_mm": 0.2,
                "alpha_settle_s": 0.9 if ctrl == "fcn" else None,
                "alpha_settle_off_s": 0.6 if ctrl == "fcn" else None,
                "alpha_max_w": 0.0,
                "ramp_s": 0.5,
                "f_cables": list(F_WITHIN),
                "f_cables_w": list(F_WITHIN),
                "r_mm": [0.0, 0.0, 0.0],
                "r_w_mm": [0.0, 0.0, -0.2],
            }
            if paper_like and ctrl == "fcn" and pos != "r0":
                cells = PAPER_TABLE2[(pos, ctrl)][:4]
                s.update(zip(("f_mean", "f_mean_w", "p", "p_w"), cells, strict=True))
            out[(pos, ctrl)] = s
    return out


def _traj() -> dict:
    out = {}
    for t in TARGETS:
        for v in SPEEDS:
            for ctrl in ("ik", "fcn"):
                out[(t, v, ctrl)] = {
                    "f_dev_mean": 1.0 if ctrl == "fcn" else 3.0,
                    "p_mean": 1.5 if ctrl == "fcn" else 4.0,
                    "p_max": 3.0,
                    "pos_err_max_mm": 1.0,
                    "alpha_settle_s": 0.3 if ctrl == "fcn" and v > 0 else None,
                }
    return out


def _report(tmp_path: Path, table2: dict, **kw) -> str:
    write_report(tmp_path, table2, _traj(), 12.0, Settings(), **kw)
    return (tmp_path / "report.md").read_text()


def test_report_tables_and_claims(tmp_path: Path) -> None:
    text = _report(tmp_path, _table2(fcn_better=True))
    paper_r1_fcn = PAPER_TABLE2[("r1", "fcn")]
    assert f"| {paper_r1_fcn[0]} | {paper_r1_fcn[1]} |" in text
    n = len(TARGETS) * len(SPEEDS)
    assert f"closer to f_ref than IK's in {n} of {n} trajectory runs" in text
    assert "in 6 of 6 stationary disturbance states" in text
    assert "|alpha| settled in 9 of 9 runs, after 0.30 to 0.30 s; within 0.7 s in 9" in text
    assert "| r1 | IK | 17.40 *fitted* |" not in text  # IK is the worse one here
    assert "| r1 | IK | 15.00 *fitted* |" in text and "| r1 | FCN | 17.40 |" in text
    assert (
        "At r0 |α| settles 0.90 s after placing starts (target 0.5–1.5 s, paper about 1 s): met"
        in text
    )
    assert "6 of 6 states within 0.05 mm." in text


def test_report_counts_a_claim_that_fails(tmp_path: Path) -> None:
    text = _report(tmp_path, _table2(fcn_better=False))
    assert "in 0 of 6 stationary disturbance states" in text


def test_fcn_cells_against_the_paper_follow_the_numbers(tmp_path: Path) -> None:
    text = _report(tmp_path, _table2(fcn_better=True, paper_like=True))
    assert "8 of 8 met." in text and "**missed**" not in text
    t2 = _table2(fcn_better=True, paper_like=True)
    t2[("r2", "fcn")]["f_mean_w"] = PAPER_TABLE2[("r2", "fcn")][1] - 1.5
    text = _report(tmp_path, t2)
    assert "7 of 8 met." in text
    assert "| r2 | f_mean_w | 15.60 | 17.1 | -1.50 | ±1: **missed** |" in text
    assert "- r2 f_mean_w: a stationary state (|α| settled)" in text
    # the statics' stationary state (16.06 N with the weight on the axis) is named beside it
    pred = stationary_cell(NOMINAL, "r2", 2.916)[0]
    assert f"has f_mean_w {pred:.2f}; this run differs from it by {15.6 - pred:+.2f}." in text
    t2[("r2", "fcn")]["f_mean_w"] = pred - 0.05  # still a miss (paper 17.1, tolerance 1 N)
    text = _report(tmp_path, t2)
    assert "differs from it by -0.05, so the miss is in the stationary state itself" in text


def test_a_limit_cycle_is_explained_with_the_nullspace_gain(tmp_path: Path) -> None:
    """An unsettled state with a high p: the reason names Eq. 13's gain and the gain margin."""
    t2 = _table2(fcn_better=True, paper_like=True)
    s = t2[("r1", "fcn")]
    s.update(f_mean_w=13.0, alpha_settle_s=None, alpha_max_w=12.0)
    s["f_cables_w"] = [20.2, 9.7, 24.0, 31.3, 3.0, 3.6, 6.4, 15.9]  # r1 with the weight, p ~ 15
    text = _report(tmp_path, t2, tuning={"paper_margins": {"gain_margin_db": 14.9}})
    line = next(ln for ln in text.splitlines() if ln.startswith("- r1 f_mean_w:"))
    assert "does not settle" in line and "more than the 14.9 dB gain margin" in line
    assert "| r1 | not settled | – |" in text


def test_settling_verdict_and_the_load_transfer_study(tmp_path: Path) -> None:
    t2 = _table2(fcn_better=True)
    t2[("r0", "fcn")]["alpha_settle_s"] = 0.3
    study = [
        {"ramp_s": r, "settle_placed_s": r + 0.13, "settle_removed_s": r + 0.13}
        for r in (0.1, 0.5, 1.0)
    ]
    text = _report(tmp_path, t2, ramp_study=study)
    assert "(target 0.5–1.5 s, paper about 1 s): **missed**" in text
    assert "| 1 | 1.13 | 0.13 | 1.13 |" in text
    assert "The settling time is the transfer time plus 0.13–0.13 s" in text


def test_fitted_and_clipped_cells_are_marked(tmp_path: Path) -> None:
    t2 = _table2(fcn_better=True)
    t2[("r1", "ik")]["f_cables_w"] = [16.6, 12.4, 19.5, 31.2, 4.6, 0.0, 8.0, 11.7]
    t2[("r2", "ik")]["f_cables_w"] = [39.4, 25.0, 23.7, F_TORQUE, 26.5, 15.3, 15.9, 25.7]
    text = _report(tmp_path, t2)
    assert (
        "| r1 | IK | 15.00 *fitted* | 20.00 | 1.00 *fitted* | 1.00 *clipped: slack cable 6* |"
        in text
    )
    assert f"*clipped: cable 4 at the {F_TORQUE:g} N torque limit*" in text
    assert text.count("*fitted* |") == 6  # IK f_mean and p at r0, r1, r2, nothing else


def test_pose_check_names_the_state_that_is_off(tmp_path: Path) -> None:
    t2 = _table2(fcn_better=True)
    t2[("r2", "ik")]["r_w_mm"] = [180.0, 0.0, -0.35]
    t2[("r2", "fcn")]["r_w_mm"] = [180.0, 0.0, -0.2]
    t2[("r2", "ik")]["f_cables_w"] = [39.4, 25.0, 23.7, F_TORQUE, 26.5, 15.3, 15.9, 25.7]
    text = _report(tmp_path, t2)
    assert (
        "5 of 6 states within 0.05 mm; where not, the IK state is the one off: r2 with the "
        f"weight on: IK cable 4 at the {F_TORQUE:g} N torque limit" in text
    )


def test_workspace_section(tmp_path: Path) -> None:
    ws = {
        "lp": {
            "r1": 179.8,
            "r2": None,
            "r3": 159.0,
            "mass": 0.25,
            "paper_mm": {"r1": 155, "r2": 182, "r3": 127},
            "line_end_mm": {"r1": 249.0, "r2": 180.0, "r3": 208.1},
        }
    }
    traj = _traj()
    traj[("r1", 0.0, "fcn")]["poses"] = [
        {"s_mm": s, "p": 1.0 if s < 140 else 2.0} for s in np.linspace(0.0, 249.0, 50)
    ]
    write_report(tmp_path, _table2(fcn_better=True), traj, 1.0, Settings(), workspace=ws)
    text = (tmp_path / "report.md").read_text()
    assert "| r0 → r1 | 249.0 | 179.8 | 155 | 137–142 | 26 mm before the border |" in text
    assert "| r0 → r2 | 180.0 | beyond the frame | 182 |" in text
    assert "Which end points lie inside: 3 of 3 as in the paper" in text


def test_limits_hit() -> None:
    assert _limits_hit(F_WITHIN) is None
    assert _limits_hit([0.0, *F_WITHIN[1:]]) == "slack cable 1"
    assert _limits_hit([*F_WITHIN[:7], F_TORQUE]) == f"cable 8 at the {F_TORQUE:g} N torque limit"


def test_eq13_nullspace_gain_is_one_within_the_limits_and_grows_with_p() -> None:
    """p = 1: alpha = -N^T (f - f_ref 1) is linear with gain 1 (N orthonormal); far beyond a
    limit with several cables almost equally violated the direction of Eq. 11 turns fast."""
    assert eq13_nullspace_gain("r0", np.array(F_WITHIN)) == pytest.approx(1.0, abs=1e-6)
    high = eq13_nullspace_gain("r1", np.array([20.2, 9.7, 24.0, 31.3, 3.0, 3.6, 6.4, 15.9]))
    assert high > 5.0


# --- FCN versus MPC (sims.experiments.comparison) ---------------------------------------------


def _run_summary(f_dev: float, t_first: float | None, pos_err: float, moved: float, p_end: float):
    """A trajectory summary with the same figures in every window (what claims() reads)."""
    from sims.experiments.metrics import WINDOWS

    window = {
        "f_dev_mean": f_dev,
        "f_dev_max": 2 * f_dev,
        "f_spread": 5.0,
        "p1_fraction": 0.5,
        "p_max": 2.0,
        "p_final": p_end,
        "pos_err_max_mm": pos_err,
        "pos_err_final_mm": pos_err,
        "samples": 10,
    }
    windows = {w: dict(window) for w in WINDOWS}
    windows["after_stop"].update(
        {"moved_mm": moved, "path_mm": moved, "s_final_mm": 160.0, "off_line_mm": 1.0}
    )
    return {
        "windows": windows,
        "motion": dict(window),
        "t_first_p_gt_1_s": t_first,
        "t_first_violation_tol_s": t_first,
        "phase_times": [0.5, 0.6, 0.7, 0.8],
        "command": "cdpr-fcn run trajectory ...",
    }


def _comparison(fcn_better: bool) -> dict:
    from sims.experiments.comparison import NOMINAL_PRESET

    presets = ("table2", NOMINAL_PRESET)
    good = {"f_dev": 0.5, "t_first": 0.2, "pos_err": 1.0}
    bad = {"f_dev": 2.0, "t_first": 0.1, "pos_err": 9.0}
    fcn, mpc = (good, bad) if fcn_better else (bad, good)
    runs = {}
    for p in presets:
        for t in TARGETS:
            runs[(p, t, "fcn")] = _run_summary(**fcn, moved=0.0, p_end=5.0)
            runs[(p, t, "mpc")] = _run_summary(**mpc, moved=40.0, p_end=1.0)
        runs[(p, "r3", "ik")] = _run_summary(**bad, moved=0.0, p_end=5.0)
    return {
        "presets": presets,
        "runs": runs,
        "pairs": {(p, t): {"f_rms_diff_N": 0.5} for p in presets for t in TARGETS},
        "variants": {},
        "actuation": {p: {"p_cmd_max": 1.0, "f_track_rms_N": 0.04} for p in presets},
        "borders_mm": {"r1": 180.0, "r2": 280.0, "r3": 159.0},
        "lengths_mm": {"r1": 249.0, "r2": 180.0, "r3": 208.1},
    }


def _cost(fcn_us: float, mpc_us: float) -> dict:
    cost = {"fcn_step_us": fcn_us, "fcn_step_p99_us": fcn_us, "mpc_step_us": mpc_us}
    cost |= {"mpc_step_p99_us": mpc_us, "mpc_qp_iterations": 1.2, "machine": "m", "command": "c"}
    for h in (10, 20):
        cost |= {f"mpc_step_us_h{h}": mpc_us, f"mpc_qp_iterations_h{h}": 1.0}
        cost |= {f"mpc_qp_iterations_max_h{h}": 3, f"mpc_qp_not_solved_h{h}": 0}
    return cost


def test_comparison_claims_follow_the_numbers():
    from sims.experiments.comparison import claims, comparison_section

    ok = claims(_comparison(fcn_better=True))
    assert all(ok[k][("table2", "r3")][0] == "holds" for k in (1, 2, 3, 4))
    assert ok[4][("table2", "r2")][0].startswith("not applicable")  # r2 ends in the workspace
    assert "FCN 0.50 N, MPC 2.00 N (FCN closer" in ok[1][("table2", "r3")][1]
    bad = claims(_comparison(fcn_better=False))
    assert all(bad[k][("none", "r3")][0] == "does not hold" for k in (2, 3))
    assert bad[1][("none", "r3")][0] == "holds in part"  # forces similar, but MPC closer
    text = "\n".join(comparison_section(_comparison(fcn_better=True), _cost(21.0, 100.0)))
    assert "| r3 | mean \\|f̄ − f_ref\\| [N] | 0.50 / 2.00 |" in text
    assert "**Cost.** FCN is 79 % faster than MPC: **holds (the saving is at least" in text
    slow = "\n".join(comparison_section(_comparison(fcn_better=True), _cost(50.0, 100.0)))
    assert "**holds in part (FCN is cheaper, by less than the paper's 79 %)**" in slow
