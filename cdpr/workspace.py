"""Wrench-feasible workspace of a redundantly-constrained CDPR (Eqs. 3, 4; Figure 5).

A pose is wrench-feasible for the external wrench g if some cable force vector f satisfies

    A^T f + g = 0                                  (Eq. 3, wrench equilibrium)
    f_min <= f_i <= f_max   for all i = 1..m        (Eq. 4, force limits)

with A^T in R^{6 x m} the structure matrix (Eq. 2). Here g is the platform's weight,
``robot.gravity_wrench(R)``, optionally for a different platform mass.

Three tests are offered (``method``):

``"lp"``
    Exact: a linear program (HiGHS) maximizes the margin t with f_min + t <= f_i <= f_max - t
    subject to Eq. 3. The pose is feasible iff t* >= -LP_TOL.
``"closed-form"``
    The closed-form force distribution of Pott/Bruckmann, f = f_m - A^{T+}(g + A^T f_m), with
    f_m = (f_min + f_max)/2: the feasible solution of Eq. 3 closest to f_m in the 2-norm
    (f_m + N alpha, Eq. 5, with alpha minimizing ||f - f_m||). Feasible iff it meets Eq. 4.
``"improved-closed-form"``
    Pott's improved closed form: cables whose force leaves the limits are fixed one at a time
    at the limit they violate most and the closed form is recomputed on the rest, while
    redundancy (more than n cables) remains.

Both closed forms only find *a* force distribution, so their workspaces are subsets of the exact
one: closed-form feasible => improved-closed-form feasible => LP feasible.

Units: m, N, kg. Positions are in the fixed frame K0; the line searches and the volume use the
orientation R = I (Section 4).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from . import POSITIONS
from .kinematics import KINEMATIC_MODELS, inverse_kinematics
from .pose import split_pose
from .robot import Robot

__all__ = [
    "METHODS",
    "PAPER_MM",
    "FORCE_TOL",
    "LP_TOL",
    "LPResult",
    "WorkspaceVolume",
    "lp_force_distribution",
    "is_feasible_lp",
    "closed_form",
    "improved_closed_form",
    "is_feasible_distribution",
    "feasible",
    "line_search",
    "workspace_volume",
    "workspace_report",
]

METHODS = ("lp", "closed-form", "improved-closed-form")

# Distances from r0 to the workspace border along the lines through r1, r2, r3 (Section 4).
PAPER_MM = {"r1": 155, "r2": 182, "r3": 127}

# A force within FORCE_TOL (N) of a limit counts as within it: absorbs rounding in A^{T+}.
FORCE_TOL = 1e-7
# The LP margin must be >= -LP_TOL (N); equal to HiGHS' default primal feasibility tolerance, so
# the LP is not asked to resolve more than it guarantees.
LP_TOL = 1e-7
# Wrench residual ||A^T f + g|| allowed, relative to the wrench scale f_max * ||A^T||_F + ||g||.
WRENCH_RTOL = 1e-9


def _wrench_tol(AT: np.ndarray, g: np.ndarray, f_max: float) -> float:
    return WRENCH_RTOL * (abs(f_max) * float(np.linalg.norm(AT)) + float(np.linalg.norm(g)) + 1.0)


def _check_limits(f_min: float, f_max: float) -> None:
    if not f_min <= f_max:
        raise ValueError(f"need f_min <= f_max, got f_min = {f_min}, f_max = {f_max}")


# --- exact test: linear program ----------------------------------------------------------------


@dataclass(frozen=True)
class LPResult:
    """Outcome of :func:`lp_force_distribution`.

    feasible : True iff some f satisfies Eqs. 3 and 4 (margin >= -LP_TOL).
    margin : t* in N, the largest t with f_min + t <= f_i <= f_max - t and A^T f + g = 0;
        -inf if Eq. 3 has no solution at all (g outside the range of A^T).
    f : (m,) the maximal-margin force distribution, N (None if Eq. 3 has no solution).
    """

    feasible: bool
    margin: float
    f: np.ndarray | None


def lp_force_distribution(AT: np.ndarray, g: np.ndarray, f_min: float, f_max: float) -> LPResult:
    """Exact wrench-feasibility test of Eqs. 3, 4 by a linear program (HiGHS).

    Solves  max t  s.t.  A^T f = -g,  f_i - t >= f_min,  f_i + t <= f_max  over (f, t), t free.
    Eqs. 3, 4 have a solution iff t* >= 0; t* is the distance (in N, infinity norm) of the best
    force distribution from the nearest limit, which makes the answer robust near the border
    and gives a signed measure of how deep inside the workspace the pose is. Since t is
    bounded above by (f_max - f_min)/2 and may decrease without bound, the LP is infeasible only
    when Eq. 3 itself has no solution.
    """
    _check_limits(f_min, f_max)
    AT = np.asarray(AT, dtype=float)
    g = np.asarray(g, dtype=float)
    n, m = AT.shape
    c = np.zeros(m + 1)
    c[-1] = -1.0
    eye = np.eye(m)
    ones = np.ones((m, 1))
    A_ub = np.block([[-eye, ones], [eye, ones]])
    b_ub = np.concatenate([np.full(m, -f_min), np.full(m, f_max)])
    A_eq = np.hstack([AT, np.zeros((n, 1))])
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=b_ub,
        A_eq=A_eq,
        b_eq=-g,
        bounds=[(None, None)] * (m + 1),
        method="highs",
    )
    if res.status == 2:  # Eq. 3 unsolvable (A^T rank deficient, g not in its range)
        return LPResult(False, -math.inf, None)
    if res.status != 0:
        raise RuntimeError(f"linprog (HiGHS) failed: status {res.status}: {res.message}")
    f = res.x[:m]
    margin = float(res.x[-1])
    # HiGHS meets the equality to its own tolerance; a larger residual means a numerical
    # failure, which must not pass as feasible.
    ok = margin >= -LP_TOL and float(np.linalg.norm(AT @ f + g)) <= max(
        1e-6, _wrench_tol(AT, g, f_max)
    )
    return LPResult(bool(ok), margin, f)


def is_feasible_lp(AT: np.ndarray, g: np.ndarray, f_min: float, f_max: float) -> bool:
    """True iff some f with f_min <= f_i <= f_max satisfies A^T f + g = 0 (Eqs. 3, 4), exactly
    (up to LP_TOL in N), by :func:`lp_force_distribution`."""
    return lp_force_distribution(AT, g, f_min, f_max).feasible


# --- closed-form force distributions -----------------------------------------------------------


def is_feasible_distribution(
    AT: np.ndarray, g: np.ndarray, f: np.ndarray, f_min: float, f_max: float
) -> bool:
    """True iff f meets Eq. 4 (within FORCE_TOL, N) and Eq. 3 (residual within WRENCH_RTOL of
    the wrench scale f_max ||A^T||_F + ||g||)."""
    f = np.asarray(f, dtype=float)
    if np.any(f < f_min - FORCE_TOL) or np.any(f > f_max + FORCE_TOL):
        return False
    return float(np.linalg.norm(AT @ f + g)) <= _wrench_tol(AT, g, f_max)


def closed_form(AT: np.ndarray, g: np.ndarray, f_min: float, f_max: float) -> np.ndarray:
    """Closed-form force distribution (Pott/Bruckmann): f = f_m - A^{T+}(g + A^T f_m).

    f_m = (f_min + f_max)/2 for every cable and A^{T+} is the Moore-Penrose pseudo-inverse. For
    full-rank A^T this solves Eq. 3 and is the solution closest to f_m (Eq. 5 with the alpha
    that minimizes ||f - f_m||_2). It may violate Eq. 4: check with
    :func:`is_feasible_distribution`.
    """
    _check_limits(f_min, f_max)
    AT = np.asarray(AT, dtype=float)
    f_m = np.full(AT.shape[1], 0.5 * (f_min + f_max))
    return f_m - np.linalg.pinv(AT) @ (np.asarray(g, dtype=float) + AT @ f_m)


def improved_closed_form(
    AT: np.ndarray, g: np.ndarray, f_min: float, f_max: float
) -> np.ndarray | None:
    """Pott's improved closed-form force distribution; None if it finds no feasible f.

    Starting with all m cables: compute :func:`closed_form` on the free cables, with the forces
    of the fixed cables moved into the wrench, g' = g + sum_{fixed j} A^T_j f_j. If it meets
    Eq. 4 the full force vector is returned (after checking Eq. 3). Otherwise, while more than
    n (the number of rows of A^T) cables are free, the cable with the largest violation
    max(f_i - f_max, f_min - f_i) is fixed at the limit it violates and the step is repeated;
    with n free cables left and a violation remaining, the pose is reported infeasible.
    """
    _check_limits(f_min, f_max)
    AT = np.asarray(AT, dtype=float)
    g = np.asarray(g, dtype=float)
    n, m = AT.shape
    f = np.empty(m)
    free = np.ones(m, dtype=bool)
    g_red = g.copy()
    while True:
        AT_free = AT[:, free]
        f[free] = closed_form(AT_free, g_red, f_min, f_max)
        f_free = f[free]
        violation = np.maximum(f_free - f_max, f_min - f_free)
        if np.all(violation <= FORCE_TOL):
            # within limits; a rank-deficient reduced A^T shows up as an equilibrium residual
            return f.copy() if is_feasible_distribution(AT, g, f, f_min, f_max) else None
        if AT_free.shape[1] <= n:
            return None
        k = int(np.argmax(violation))
        i = int(np.flatnonzero(free)[k])
        f[i] = f_max if f_free[k] > f_max else f_min
        free[i] = False
        g_red = g_red + AT[:, i] * f[i]


# --- poses ------------------------------------------------------------------------------------


def _check_method(method: str, kinematics: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if kinematics not in KINEMATIC_MODELS:
        raise ValueError(f"kinematics must be one of {KINEMATIC_MODELS}, got {kinematics!r}")


def _with_mass(robot: Robot, mass: float | None) -> Robot:
    if mass is None:
        return robot
    if not (math.isfinite(mass) and mass > 0.0):
        raise ValueError(f"platform mass must be a finite number > 0 kg, got {mass}")
    return robot.with_(mass=float(mass))


def _feasible_AT(AT: np.ndarray, g: np.ndarray, robot: Robot, method: str) -> bool:
    if method == "lp":
        # cheap sufficient test first: an improved-closed-form solution is an LP certificate
        f = improved_closed_form(AT, g, robot.f_min, robot.f_max)
        return f is not None or is_feasible_lp(AT, g, robot.f_min, robot.f_max)
    if method == "closed-form":
        f = closed_form(AT, g, robot.f_min, robot.f_max)
        return is_feasible_distribution(AT, g, f, robot.f_min, robot.f_max)
    return improved_closed_form(AT, g, robot.f_min, robot.f_max) is not None


def _feasible_rR(
    robot: Robot, r: np.ndarray, R: np.ndarray, method: str, kinematics: str, g: np.ndarray
) -> bool:
    try:
        kin = inverse_kinematics(robot, model=kinematics, r=r, R=R)
    except ValueError:
        return False  # cable model undefined at this pose: not part of any workspace
    # the robot's degrees of freedom only (a planar robot: x, y, rotation about z)
    return _feasible_AT(robot.dof_rows(kin.AT), robot.dof_rows(g), robot, method)


def _position(robot: Robot, v: Sequence[float] | np.ndarray) -> np.ndarray:
    """A position (3,) in K0; a planar robot's may be given as [x, y] (z = 0, its plane)."""
    v = np.asarray(v, dtype=float)
    return np.append(v, 0.0) if robot.motion == "planar" and v.shape == (2,) else v


def feasible(
    robot: Robot,
    x: Sequence[float] | np.ndarray,
    method: str = "lp",
    kinematics: str = "pulley",
    mass: float | None = None,
) -> bool:
    """Is the pose x wrench-feasible (Eqs. 3, 4) under the platform's weight?

    x : pose [r; phi] (6,) with Cardan angles (see :mod:`cdpr.pose`), or a position r (3,) at
        orientation R = I; m and rad. A planar robot (``robot.motion``): its pose [x, y, theta]
        (3,), or a position [x, y] (2,) at theta = 0.
    method : "lp" (exact), "closed-form" or "improved-closed-form".
    kinematics : cable model of :func:`cdpr.kinematics.inverse_kinematics` ("point", "pulley").
    mass : platform mass in kg for g = robot.gravity_wrench(R) (default: the robot's).

    A pose where the cable model is undefined (a distal anchor on a swivel axis or inside a
    pulley) is reported infeasible.
    """
    _check_method(method, kinematics)
    robot = _with_mass(robot, mass)
    x = np.asarray(x, dtype=float)
    if robot.motion == "planar" and x.shape in ((2,), (3,)):
        x = robot.spatial_pose(x if x.shape == (3,) else np.append(x, 0.0))
    if x.shape == (3,):
        r, R = x.copy(), np.eye(3)
    else:
        r, R = split_pose(x)
    return _feasible_rR(robot, r, R, method, kinematics, robot.gravity_wrench(R))


# --- line search ------------------------------------------------------------------------------


def _frame_box(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
    if robot.motion == "planar":  # the plane z = 0
        lo[2] = hi[2] = 0.0
    return lo, hi


def _distance_to_box(origin: np.ndarray, e: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Distance along the unit vector e from origin (inside the box) to the box surface."""
    with np.errstate(divide="ignore", invalid="ignore"):  # e_i = 0 (e.g. z of a planar robot)
        t_hi = np.where(e > 0, (hi - origin) / e, np.inf)
        t_lo = np.where(e < 0, (lo - origin) / e, np.inf)
    return float(min(t_hi.min(), t_lo.min()))


def line_search(
    robot: Robot,
    target: Sequence[float] | np.ndarray,
    method: str = "lp",
    kinematics: str = "pulley",
    mass: float | None = None,
    *,
    origin: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    step: float = 5e-3,
    tol: float = 1e-4,
    max_distance: float | None = None,
) -> float | None:
    """Distance (m) from ``origin`` along the ray through ``target`` to the workspace border.

    The ray r(s) = origin + s e, e = (target - origin)/||target - origin||, at R = I, is sampled
    every ``step`` m from s = 0 until the first infeasible point (:func:`feasible`); the border is
    then bracketed by bisection until the bracket is at most ``tol`` wide and its midpoint is
    returned (so the border lies within tol/2 of it). The line may extend past ``target``.

    max_distance : end of the search, m; default: where the ray leaves the bounding box of the
        proximal anchors a_i (the frame).
    Returns None if every sample up to max_distance is feasible, and 0.0 if the origin itself is
    infeasible. A border between two feasible samples (a gap narrower than ``step``) is missed.
    """
    _check_method(method, kinematics)
    if not (step > 0 and tol > 0):
        raise ValueError(f"step and tol must be > 0, got step = {step}, tol = {tol}")
    robot = _with_mass(robot, mass)
    origin = _position(robot, origin)
    d = _position(robot, target) - origin
    norm = float(np.linalg.norm(d))
    if norm == 0.0:
        raise ValueError("target must differ from origin")
    e = d / norm
    if max_distance is None:
        max_distance = _distance_to_box(origin, e, *_frame_box(robot))
    R = np.eye(3)
    g = robot.gravity_wrench(R)

    def ok(s: float) -> bool:
        return _feasible_rR(robot, origin + s * e, R, method, kinematics, g)

    if not ok(0.0):
        return 0.0
    lo = 0.0
    hi = None
    n_steps = math.ceil(max_distance / step)
    for k in range(1, n_steps + 1):
        s = min(k * step, max_distance)
        if not ok(s):
            hi = s
            break
        lo = s
    if hi is None:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --- volume -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorkspaceVolume:
    """Grid estimate of the wrench-feasible workspace of positions at R = I.

    points : (k, 3) feasible grid points, m.
    grid_volume : k * resolution^3, m^3.
    hull_volume : volume of the convex hull of ``points``, m^3 (0 if fewer than 4 points or
        degenerate). The workspace need not be convex, so the hull may overestimate it.
    hull : the scipy ConvexHull (None when degenerate).
    resolution : grid spacing, m.
    evaluated : number of grid points tested.
    """

    points: np.ndarray
    grid_volume: float
    hull_volume: float
    hull: ConvexHull | None
    resolution: float
    evaluated: int


def workspace_volume(
    robot: Robot,
    method: str = "lp",
    kinematics: str = "pulley",
    mass: float | None = None,
    resolution: float = 0.03,
    *,
    connected: bool = True,
) -> WorkspaceVolume:
    """Volume of the wrench-feasible positions (R = I) inside the frame's bounding box; for a
    planar robot the area (m^2) of those in its plane z = 0 (theta = 0).

    A cubic grid with spacing ``resolution`` (m), aligned so that the home position (r0 = 0 for
    the Mini) is a grid point, covers
    the bounding box of the proximal anchors. Each grid point is a cell of volume resolution^3,
    so grid_volume = (number of feasible points) * resolution^3 (error of the order of the
    surface area times the resolution).

    connected : True (default) floods the grid from r0 through face neighbours and so measures
        the connected part of the workspace that contains home (the one the trajectories of Eq. 21
        run in), testing only it and its one-cell shell; False tests every grid point.
    """
    _check_method(method, kinematics)
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    robot = _with_mass(robot, mass)
    lo, hi = _frame_box(robot)
    home = robot.spatial_pose(robot.home)[:3]
    i_lo = np.ceil((lo - home) / resolution - 1e-9).astype(int)
    i_hi = np.floor((hi - home) / resolution + 1e-9).astype(int)
    shape = tuple(int(v) for v in i_hi - i_lo + 1)
    R = np.eye(3)
    g = robot.gravity_wrench(R)
    state = np.zeros(shape, dtype=np.int8)  # 0 untested, 1 feasible, -1 infeasible

    def test(idx: tuple[int, int, int]) -> bool:
        r = home + (np.asarray(idx) + i_lo) * resolution
        ok = _feasible_rR(robot, r, R, method, kinematics, g)
        state[idx] = 1 if ok else -1
        return ok

    if connected:
        start = tuple(int(v) for v in -i_lo)
        if test(start):
            queue = deque([start])
            while queue:
                idx = queue.popleft()
                for axis in range(3):
                    for step in (-1, 1):
                        nb = list(idx)
                        nb[axis] += step
                        if not 0 <= nb[axis] < shape[axis]:
                            continue
                        nbt = (nb[0], nb[1], nb[2])
                        if state[nbt] == 0 and test(nbt):
                            queue.append(nbt)
    else:
        for idx in np.ndindex(*shape):
            test(idx)

    points = home + (np.argwhere(state == 1) + i_lo) * resolution
    planar = robot.motion == "planar"  # one layer z = 0: areas (m^2), the hull of (x, y)
    hull = None
    hull_volume = 0.0
    if len(points) >= (3 if planar else 4):
        try:
            hull = ConvexHull(points[:, :2] if planar else points)
            hull_volume = float(hull.volume)
        except QhullError:  # all points coplanar
            hull = None
    return WorkspaceVolume(
        points=points,
        grid_volume=float(len(points) * resolution ** (2 if planar else 3)),
        hull_volume=hull_volume,
        hull=hull,
        resolution=float(resolution),
        evaluated=int(np.count_nonzero(state)),
    )


# --- report -----------------------------------------------------------------------------------


def workspace_report(
    robot: Robot,
    kinematics: str = "pulley",
    method: str = "lp",
    mass: float | None = None,
) -> dict[str, object]:
    """Distances from r0 to the workspace border on the lines through r1, r2, r3 (Eq. 21).

    Returns a JSON-serializable dict: ``r1``, ``r2``, ``r3`` in mm rounded to 0.1 mm (None where
    the line stays feasible up to the frame's bounding box), ``kinematics``, ``method``,
    ``mass`` (the platform mass used, kg), ``paper_mm`` (the paper's 155, 182, 127 mm, computed
    there from a measured wrench with another force distribution method) and ``line_end_mm``
    (the distances ||r_k - r0|| in mm).
    """
    _check_method(method, kinematics)
    robot = _with_mass(robot, mass)
    r0 = np.asarray(POSITIONS["r0"], dtype=float)
    out: dict[str, object] = {}
    line_end: dict[str, float] = {}
    for key in ("r1", "r2", "r3"):
        target = np.asarray(POSITIONS[key], dtype=float)
        d = line_search(robot, target, method, kinematics, origin=r0)
        out[key] = None if d is None else round(d * 1e3, 1)
        line_end[key] = round(float(np.linalg.norm(target - r0)) * 1e3, 1)
    out.update(
        kinematics=kinematics,
        method=method,
        mass=float(robot.mass),
        paper_mm=dict(PAPER_MM),
        line_end_mm=line_end,
    )
    return out
