"""Where Algorithm 2 outruns its own tuning: the local gain of Algorithm 2 at FCN's stationary
state over the workspace, beside the loop's gain margin (docs/fcn-gain.md).

The paper tunes the PID at p = 1, where Algorithm 2's map from a nullspace force change to
alpha is -I (gain 1). Beyond the force limits the same map has the gain
:func:`fcn_fmu.algorithm.algorithm_gain` (kappa); the loop of the paper's gains then has the
margin it was designed with divided by kappa, and none left where kappa exceeds the gain margin
(as a factor). The map evaluates kappa at FCN's stationary forces (:mod:`fcn_fmu.stationary`:
what the loop converges to, if it converges) on the lines from the robot's home through its
named points (the Mini: Eq. 21's r0 -> r1, r2, r3) and on a plane through home, at R = I, with
the platform's weight and an optional payload. Poses where no force distribution balances the
weight (outside the wrench-closure workspace) are left out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr import Robot, inverse_kinematics
from cdpr.forces import P_SCALE_PAPER
from fcn_fmu.algorithm import PAPER_GAINS, T_F_DEFAULT, algorithm_gain, nullspace
from fcn_fmu.stationary import stationary_forces
from sims.experiments.scenarios import robot_home, robot_points

__all__ = ["LINE_SAMPLES", "PLANE_SAMPLES", "gain_at", "gain_map", "loop_margin_db"]

#: samples per line (home to the point, both included) and per side of the plane's grid
LINE_SAMPLES = 31
PLANE_SAMPLES = 15


def gain_at(
    robot: Robot, pose: np.ndarray, mass: float = 0.0, p_scale: float = P_SCALE_PAPER
) -> tuple[float, float] | None:
    """(kappa, p) at FCN's stationary state at the spatial pose (6,) with ``mass`` kg on the
    platform, or None where no stationary state exists (IK undefined, or no forces balance the
    wrench)."""
    try:
        AT = robot.dof_rows(inverse_kinematics(robot, pose).AT)
        g = robot.dof_rows(robot.gravity_wrench(np.eye(3), mass))
        s = stationary_forces(AT, g, robot.f_ref, robot.f_min, robot.f_max, p_scale)
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(s.f)):
        return None
    kappa = algorithm_gain(s.f, nullspace(AT), robot.f_ref, robot.f_min, robot.f_max, p_scale)
    return kappa, s.p


def loop_margin_db(
    fmu_dir: str | Path, position: tuple[float, float, float], T_f: float = T_F_DEFAULT
) -> float | None:
    """The paper's gains' gain margin (dB; None: infinite) on the loop identified at
    ``position`` (m, R = I) by the tuning procedure's P-only step (``cdpr-fcn tune``: the
    discrete output-error model, the PID as FcnController.fmu runs it), on the FMUs in
    ``fmu_dir``."""
    from sims.experiments.tuning import DEFAULT_K_P_STEP, fit_discrete_model
    from sims.experiments.tuning.data import run_step_experiment
    from sims.experiments.tuning.design import margins_of

    data = run_step_experiment(DEFAULT_K_P_STEP, 15.0, 20.0, 1.0, 3.0, position, fmu_dir)
    gains = {k: PAPER_GAINS[k] for k in ("K_p", "K_i", "K_d")}
    m = margins_of(fit_discrete_model(data), **gains, T_f=T_f, discrete_pid=True)
    return m["gain_margin_db"]


def _plane(robot: Robot, home: np.ndarray, n: int) -> list[np.ndarray]:
    """A grid of n x n poses on the plane through home spanned by the robot's moving
    coordinates x, y (z fixed at home's), inside the box of its proximal anchors."""
    lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
    xs = np.linspace(lo[0], hi[0], n + 2)[1:-1]
    ys = np.linspace(lo[1], hi[1], n + 2)[1:-1]
    poses = []
    for x in xs:
        for y in ys:
            p = home.copy()
            p[0], p[1] = x, y
            poses.append(p)
    return poses


def gain_map(
    robot: Robot,
    margin_db: float | None,
    mass: float = 0.0,
    *,
    line_samples: int = LINE_SAMPLES,
    plane_samples: int = PLANE_SAMPLES,
    p_scale: float = P_SCALE_PAPER,
) -> dict[str, Any]:
    """Algorithm 2's gain at FCN's stationary state on the lines and the plane (module
    docstring), against the loop's gain margin ``margin_db`` (dB; None: infinite).

    Returns
    -------
    ``{"gain_max", "margin" (the margin as a factor, 10^(dB/20); None: infinite), "margin_db",
    "unstable_fraction" (of the evaluated grid points, lines and plane, where kappa exceeds the
    margin), "points" (evaluated), "mass", "lines": {point: {"line_mm", "gain_max",
    "first_unstable_mm" (None: nowhere), "samples": [[distance_mm, kappa, p], ...]}},
    "plane": [[x, y, kappa, p], ...]}``.
    """
    margin = None if margin_db is None else float(10.0 ** (margin_db / 20.0))
    home = robot_home(robot)
    lines: dict[str, Any] = {}
    kappas: list[float] = []
    for name, point in robot_points(robot).items():
        length = float(np.linalg.norm(point[:3] - home[:3]))
        if length == 0.0:
            continue
        samples = []
        for t in np.linspace(0.0, 1.0, line_samples):
            got = gain_at(robot, home + t * (point - home), mass, p_scale)
            if got is not None:
                samples.append([t * length * 1e3, got[0], got[1]])
                kappas.append(got[0])
        over = [float(s[0]) for s in samples if margin is not None and s[1] > margin]
        lines[name] = {
            "line_mm": length * 1e3,
            "gain_max": max((s[1] for s in samples), default=None),
            "first_unstable_mm": over[0] if over else None,
            "samples": samples,
        }
    plane = []
    for pose in _plane(robot, home, plane_samples):
        got = gain_at(robot, pose, mass, p_scale)
        if got is not None:
            plane.append([float(pose[0]), float(pose[1]), got[0], got[1]])
            kappas.append(got[0])
    n_over = sum(1 for k in kappas if margin is not None and k > margin)
    return {
        "gain_max": max(kappas, default=None),
        "margin": margin,
        "margin_db": margin_db,
        "unstable_fraction": n_over / len(kappas) if kappas else None,
        "points": len(kappas),
        "mass": float(mass),
        "lines": lines,
        "plane": plane,
    }
