"""Robot check: is a robot description usable, and what does it hold at home?

:func:`check_robot` computes, at the robot's home pose (``Robot.home``): the number of cables m,
the degrees of freedom n and the nullspace dimension m - n of A^T (Eq. 5), the cable lengths, the
wrench feasibility under the platform's weight (Eqs. 3, 4, by the exact linear program of
:mod:`cdpr.workspace`), the IK pretension (the solution of Eq. 3 nearest to f_ref 1 in the
2-norm, the forces a position-controlled robot is calibrated to at home) and, with a function
passed in, FCN's stationary forces (cdpr is the bottom layer: the caller passes
``fcn_fmu.stationary.stationary_forces``). Each problem found is one :class:`Problem` naming the
robot-file field it concerns. Errors, which make the robot unusable for the plant and the
controllers:

- m <= n (no nullspace: not redundantly constrained);
- coincident anchors: two cables leaving the same proximal anchor a_i, or a cable whose anchors
  a_i and r + R b_i coincide at home (length 0);
- the cable model undefined at home (a distal anchor on a swivel axis or inside a pulley);
- a singular A^T at home (rank < n, or a condition number above :data:`SINGULAR_COND`);
- a home pose that is not wrench-feasible;
- an IK pretension at home outside [f_min, f_max] (the plant calibrates its drives to it).

A robot of either motion type (``Robot.motion``) is checked on its own degrees of freedom: the
rows ``Robot.dof_index`` of the spatial A^T and wrench.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .forces import followable_acceleration, home_pretension, reference_distribution
from .kinematics import check_model, inverse_kinematics
from .pose import rotation_matrix
from .robot import Robot
from .workspace import lp_force_distribution

__all__ = [
    "Problem",
    "RobotCheck",
    "Stationary",
    "check_robot",
    "reference_distribution",
    "home_pretension",
    "followable_acceleration",
    "structure_condition",
    "SINGULAR_COND",
    "ANCHOR_TOL",
]

Stationary = Callable[[np.ndarray, np.ndarray, float, float, float], np.ndarray]
"""A function (A^T (n, m), g (n,), f_ref, f_min, f_max) -> FCN's stationary forces (m,), N."""

SINGULAR_COND = 1.0 / math.sqrt(np.finfo(float).eps)
"""Condition number (about 6.7e7) of the dimensionless A^T beyond which it counts as singular:
the forces solving Eq. 3 then carry a relative rounding error cond * eps above sqrt(eps), i.e.
half of the float64 digits are lost, and a force distribution means nothing physically."""

ANCHOR_TOL = 1e-6
"""Distance (m) below which two anchors count as coincident: 1 um, far below the size of any
pulley or eyelet (a real anchor is millimetres wide) and far above the rounding of coordinates
of a few metres (1e-15 m)."""


@dataclass(frozen=True)
class Problem:
    """One finding of :func:`check_robot`: the robot-file field it concerns (``home.pose``,
    ``cable[3].a``, ``cables.f_ref``, ...), what is wrong, and whether it is an error (the robot
    cannot be used) or a warning."""

    field: str
    message: str
    error: bool = True

    def __str__(self) -> str:
        return f"{'error' if self.error else 'warning'}: {self.field}: {self.message}"

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``field``, ``message``, ``severity`` ("error" or "warning")."""
        return {
            "field": self.field,
            "message": self.message,
            "severity": "error" if self.error else "warning",
        }


@dataclass(frozen=True)
class RobotCheck:
    """Outcome of :func:`check_robot` (JSON form: :meth:`to_dict`).

    name, source, motion : the robot's name, file and motion type.
    m, n, nullspace_dim : cables, degrees of freedom, m - n.
    home : (n,) home pose, m and rad.
    lengths : (m,) cable lengths at home, m (None if the cable model is undefined there).
    condition : condition number of the dimensionless A^T at home (None if not computed).
    wrench_feasible : whether some f in [f_min, f_max] balances the weight at home (Eqs. 3, 4).
    margin : the LP's largest distance of such an f from the nearest limit, N (negative: by how
        much the best distribution misses the limits; None if not computed).
    f_ik : (m,) IK pretension at home, N (:func:`reference_distribution`).
    f_fcn : (m,) FCN's stationary forces at home, N (None without a ``stationary`` function).
    points : name -> whether that named pose is wrench-feasible (None: cable model undefined).
    default_motion : Trajectory.fmu's default motion home -> ``Robot.default_goal``: ``goal``
        (name), ``length`` (m), ``border`` (distance from home along it to the wrench-feasible
        border, m; None if the whole line is feasible or the goal turns the platform),
        ``leaves_workspace`` (measured), ``declared`` (the file's
        ``trajectory.leaves_workspace``), ``a_max`` (the file's) and ``a_followable``
        (:func:`followable_acceleration` along it; None without motion).
    problems : the findings, errors and warnings.
    """

    name: str
    source: str
    motion: str
    m: int
    n: int
    nullspace_dim: int
    home: np.ndarray
    lengths: np.ndarray | None
    condition: float | None
    wrench_feasible: bool
    margin: float | None
    f_ik: np.ndarray | None
    f_fcn: np.ndarray | None
    f_limits: tuple[float, float, float]
    points: dict[str, bool | None] = field(default_factory=dict)
    default_motion: dict[str, Any] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)

    @property
    def errors(self) -> list[Problem]:
        """The problems that make the robot unusable."""
        return [p for p in self.problems if p.error]

    @property
    def ok(self) -> bool:
        """True iff no problem is an error."""
        return not self.errors

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable dict; the keys ``m``, ``n``, ``nullspace_dim``, ``home``,
        ``lengths``, ``wrench_feasible``, ``f_ik``, ``f_fcn``, ``problems`` (a list of
        :meth:`Problem.to_dict`) and beside them ``name``, ``source``, ``motion``,
        ``condition``, ``margin``, ``f_min``, ``f_max``, ``f_ref``, ``points``, ``ok``."""

        def lst(a: np.ndarray | None) -> list[float] | None:
            return None if a is None else [float(v) for v in a]

        f_min, f_max, f_ref = self.f_limits
        return {
            "name": self.name,
            "source": self.source,
            "motion": self.motion,
            "m": self.m,
            "n": self.n,
            "nullspace_dim": self.nullspace_dim,
            "home": lst(self.home),
            "lengths": lst(self.lengths),
            "condition": self.condition,
            "wrench_feasible": self.wrench_feasible,
            "margin": self.margin,
            "f_min": f_min,
            "f_max": f_max,
            "f_ref": f_ref,
            "f_ik": lst(self.f_ik),
            "f_fcn": lst(self.f_fcn),
            "points": dict(self.points),
            "default_motion": dict(self.default_motion),
            "problems": [p.to_dict() for p in self.problems],
            "ok": self.ok,
        }


def structure_condition(robot: Robot, AT: np.ndarray) -> float:
    """Condition number of A^T (n, m) made dimensionless: the moment rows divided by the
    platform's size L = max_i ||b_i|| (so that forces and moments / L are alike in scale and the
    result does not depend on the unit of length); inf if A^T has rank < n or L = 0 (a point
    platform cannot take moments)."""
    scale = float(np.max(np.linalg.norm(robot.b, axis=1)))
    if scale == 0.0:
        return math.inf
    rows = np.array([1.0 if i < 3 else 1.0 / scale for i in robot.dof_index])
    s = np.linalg.svd(rows[:, None] * np.asarray(AT, dtype=float), compute_uv=False)
    return math.inf if s[-1] == 0.0 else float(s[0] / s[-1])


def _anchor_problems(robot: Robot) -> list[Problem]:
    out = []
    for j in range(robot.m):
        for i in range(j):
            if np.linalg.norm(robot.a[j] - robot.a[i]) < ANCHOR_TOL:
                out.append(
                    Problem(
                        f"cable[{j + 1}].a",
                        f"coincides with cable[{i + 1}].a (two cables cannot leave one anchor)",
                    )
                )
    return out


def _feasible_at(robot: Robot, x: np.ndarray, model: str) -> bool | None:
    x6 = robot.spatial_pose(x)
    try:
        kin = inverse_kinematics(robot, x6, model)
    except ValueError:
        return None
    g = robot.dof_rows(robot.gravity_wrench(rotation_matrix(x6[3:])))
    return lp_force_distribution(robot.dof_rows(kin.AT), g, robot.f_min, robot.f_max).feasible


def check_robot(
    robot: Robot, stationary: Stationary | None = None, model: str = "pulley"
) -> RobotCheck:
    """Check ``robot`` at its home pose (see the module docstring).

    Parameters
    ----------
    robot : the robot description.
    stationary : FCN's stationary forces, (A^T (n, m), g (n,), f_ref, f_min, f_max) -> f (m,),
        N; e.g. ``fcn_fmu.stationary.stationary_forces`` with the controller's p_scale bound.
        None: ``f_fcn`` is not computed.
    model : cable model of :func:`cdpr.kinematics.inverse_kinematics` ("pulley" or "point").

    Returns
    -------
    RobotCheck
        The figures at home and the problems found; ``ok`` is False if any is an error.
    """
    check_model(model)
    m, n = robot.m, robot.n
    problems: list[Problem] = []
    if m <= n:
        problems.append(
            Problem("cable", f"a redundantly-constrained CDPR needs m > n = {n} cables, got {m}")
        )
    problems += _anchor_problems(robot)

    home = robot.home
    x6 = robot.spatial_pose(home)
    R = rotation_matrix(x6[3:])
    exits = x6[:3] + robot.b @ R.T
    for i in np.flatnonzero(np.linalg.norm(robot.a - exits, axis=1) < ANCHOR_TOL):
        problems.append(
            Problem(
                f"cable[{i + 1}].b",
                "coincides with its proximal anchor a at home (cable length 0): move home.pose "
                "or the anchor",
            )
        )

    lengths = condition = margin = f_ik = f_fcn = None
    feasible = False
    kin = None
    if not any(p.field.endswith(".b") for p in problems):
        try:
            kin = inverse_kinematics(robot, x6, model)
        except ValueError as exc:
            problems.append(Problem("home.pose", f"{exc} at home"))
    if kin is not None:
        lengths = kin.l.copy()
        AT = robot.dof_rows(kin.AT)
        g = robot.dof_rows(robot.gravity_wrench(R))
        condition = structure_condition(robot, AT)
        singular = not condition <= SINGULAR_COND
        if singular:
            rank = int(np.linalg.matrix_rank(AT))
            problems.append(
                Problem(
                    "home.pose",
                    f"A^T is singular at home (rank {rank} of {n}, condition number "
                    f"{condition:.3g} > {SINGULAR_COND:.3g}): the cables cannot control every "
                    "degree of freedom there; check the anchors a, b and home.pose",
                )
            )
        lp = lp_force_distribution(AT, g, robot.f_min, robot.f_max)
        feasible = lp.feasible
        margin = float(lp.margin)
        if not feasible:
            if math.isinf(margin):
                why = "no cable forces balance the platform's weight there (Eq. 3)"
            else:
                why = (
                    f"the best force distribution misses the limits [f_min, f_max] = "
                    f"[{robot.f_min:g}, {robot.f_max:g}] N by {-margin:.4g} N"
                )
            problems.append(Problem("home.pose", f"home is not wrench-feasible: {why}"))
        if not singular:
            f_ik = reference_distribution(AT, g, robot.f_ref)
            lo, hi = float(f_ik.min()), float(f_ik.max())
            if lo < robot.f_min or hi > robot.f_max:
                problems.append(
                    Problem(
                        "cables.f_ref",
                        f"the IK pretension at home (the forces of Eq. 3 nearest to f_ref = "
                        f"{robot.f_ref:g} N, which the plant calibrates its drives to) spans "
                        f"[{lo:.4g}, {hi:.4g}] N, outside [f_min, f_max] = [{robot.f_min:g}, "
                        f"{robot.f_max:g}] N: choose another f_ref or home.pose",
                    )
                )
            if stationary is not None and feasible:
                try:
                    f_fcn = np.asarray(
                        stationary(AT, g, robot.f_ref, robot.f_min, robot.f_max), dtype=float
                    )
                except ValueError as exc:
                    problems.append(
                        Problem("home.pose", f"FCN's stationary forces: {exc}", error=False)
                    )

    points = {key: _feasible_at(robot, pose, model) for key, pose in robot.points.items()}
    for key, ok in points.items():
        if ok is None:
            problems.append(
                Problem(f"points.{key}", "the cable model is undefined there", error=False)
            )
    motion = _default_motion(robot, model) if feasible else {}
    if motion.get("a_followable") is not None and robot.trajectory_a_max > motion["a_followable"]:
        problems.append(
            Problem(
                "trajectory.a_max",
                f"the default motion accelerates at {robot.trajectory_a_max:g} m/s^2; half the "
                f"force slack at home allows {motion['a_followable']:.3g} m/s^2 along it: more "
                "saturates or slackens cables whatever the controller does",
                error=False,
            )
        )
    if motion.get("leaves_workspace") and not motion["declared"]:
        problems.append(
            Problem(
                "trajectory.goal",
                f"the default motion home -> {motion['goal']} crosses the wrench-feasible "
                f"border {motion['border']:.4g} m from home (of {motion['length']:.4g} m): choose "
                "a goal inside, or declare it with trajectory.leaves_workspace = true",
                error=False,
            )
        )
    return RobotCheck(
        name=robot.name,
        source=robot.source,
        motion=robot.motion,
        m=m,
        n=n,
        nullspace_dim=m - n,
        home=home.copy(),
        lengths=lengths,
        condition=condition,
        wrench_feasible=bool(feasible),
        margin=margin,
        f_ik=f_ik,
        f_fcn=f_fcn,
        f_limits=(robot.f_min, robot.f_max, robot.f_ref),
        points=points,
        default_motion=motion,
        problems=problems,
    )


def _default_motion(robot: Robot, model: str) -> dict[str, Any]:
    """Trajectory.fmu's default motion home -> ``robot.default_goal`` against the workspace:
    the straight line of positions at R = I (:func:`cdpr.workspace.line_search`, exact LP),
    searched up to the goal."""
    from .workspace import line_search

    start, goal = robot.spatial_pose(robot.home), robot.spatial_pose(robot.default_goal)
    length = float(np.linalg.norm(goal[:3] - start[:3]))
    out: dict[str, Any] = {
        "goal": robot.default_goal_name,
        "length": length,
        "border": None,
        "leaves_workspace": False,
        "declared": robot.leaves_workspace,
        "a_max": robot.trajectory_a_max,
        "a_followable": None,
    }
    distance = float(np.linalg.norm(goal - start))
    if distance > 0.0:
        out["a_followable"] = followable_acceleration(robot, (goal - start) / distance, model=model)
    if length == 0.0 or np.any(start[3:] != 0.0) or np.any(goal[3:] != 0.0):
        return out  # no line of positions at R = I to search
    step = min(5e-3, length / 20.0)
    border = line_search(
        robot, goal[:3], kinematics=model, origin=start[:3], step=step, max_distance=length
    )
    if border is not None and border < length:
        out["border"], out["leaves_workspace"] = border, True
    return out
