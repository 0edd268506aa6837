"""Statics of the true plant: drive calibration, static equilibrium, static IK forces (Table 2).

Cable law at rest (Eq. 7 with zero rates, unilateral): f_i = max(0, k_c (l_i / L0_i - 1)) with
L0_i = r_w theta_i the unstrained length. In static equilibrium the drive's integral action
makes theta exactly the drive's target, so for a command l_cmd

    L0 = l_cmd + delta_cal + e_zero                                         (calibration map)

with delta_cal from :func:`calibration` and e_zero the cable-length zero offsets (model errors).
The platform then rests at the pose x where A^T(x) f(x) + g(x) + w_ext = 0 (Eq. 3).

A planar robot (:attr:`cdpr.robot.Robot.motion`, embedded as spatial with z = a = b = 0 locked)
needs only the rows of its degrees of freedom (x, y, rotation about z; :meth:`Robot.dof_rows`)
of Eq. 3: the plane's reaction takes the locked rows (the weight of a horizontal robot). Its
statics solve for the free coordinates only and refuse poses with nonzero locked coordinates
(:func:`check_locked`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr.forces import reference_distribution, violation_p
from cdpr.kinematics import Kinematics, inverse_kinematics
from cdpr.pose import angular_velocity_matrix, rotation_matrix
from cdpr.robot import Robot

from .errors import PlantParameterError, PlantStateError
from .params import ModelErrors

__all__ = [
    "LOCKED_NAMES",
    "check_locked",
    "Calibration",
    "calibration",
    "static_forces",
    "static_equilibrium",
    "IKStatics",
    "ik_static_forces",
    "stiffness_matrix",
]


LOCKED_NAMES = {2: "z", 3: "a (rotation about x)", 4: "b (rotation about y)"}
"""The locked coordinates of a planar robot: index in the pose [x, y, z, a, b, c] -> name."""
_LOCKED_TWIST = {2: "v_z", 3: "omega_x", 4: "omega_y"}


def check_locked(
    robot: Robot,
    x: np.ndarray,
    what: str,
    error: type[Exception] = PlantParameterError,
) -> None:
    """Refuse a pose (or a twist [v; omega]) of a planar robot with a nonzero locked coordinate.

    Parameters
    ----------
    robot : the robot; nothing is checked unless its motion is ``"planar"``.
    x : (6,) spatial pose [x, y, z, a, b, c] (m, rad), or a twist [v; omega] (m/s, rad/s) when
        ``what`` names one ("twist" in it).
    what : the input's name for the message (e.g. ``"parameter 'x0'"``).
    error : the exception class raised.

    Raises
    ------
    ``error`` naming the first locked coordinate (z, a, b; or v_z, omega_x, omega_y) that is not
    exactly 0: a planar robot's platform moves in the plane z = 0 and turns about z only.
    """
    if robot.motion != "planar":
        return
    names = _LOCKED_TWIST if "twist" in what else LOCKED_NAMES
    for j, name in names.items():
        if x[j] != 0.0:
            raise error(
                f"{what}: {name} = {float(x[j])!r}, but {robot.name!r} is a planar robot, whose "
                f"platform moves in the plane z = 0 and turns about z only ({name} is locked "
                "at 0; its pose is [x, y, theta])"
            )


@dataclass(frozen=True)
class Calibration:
    """Drive calibration at the calibration pose x_cal of the NOMINAL robot: its home pose
    (``Robot.home``; the origin, R = I, for the IPAnema Mini), where ``robot check`` reports the
    IK pretension and where a real robot is referenced.

    f_cal : (m,) pretension the controller is calibrated for, the feasible distribution nearest
        to f_ref 1: f_cal = f_ref 1 - A^{T+} (A^T f_ref 1 + g)  (Eq. 5 with the nullspace part
        nearest to f_ref 1), N.
    l_cal : (m,) nominal cable lengths at x_cal, m.
    delta : (m,) calibration offset, m: the drive's unstrained length for a command l is
        l + delta; delta = l_cal / (1 + f_cal / k_c) - l_cal, so that Eq. 7 at rest gives f_cal.
    """

    f_cal: np.ndarray
    l_cal: np.ndarray
    delta: np.ndarray
    x_cal: np.ndarray


def calibration(robot: Robot, model: str = "pulley") -> Calibration:
    """Calibration offsets of the drives (see :class:`Calibration`). Raises PlantParameterError
    if f_cal violates the force limits f_min <= f_cal <= f_max (Eq. 4)."""
    x_cal = robot.spatial_pose(robot.home)
    kin = inverse_kinematics(robot, x_cal, model)
    g = robot.gravity_wrench(rotation_matrix(x_cal[3:]))
    # the rows of its degrees of freedom (module docstring): a planar robot's plane takes the rest
    f_cal = reference_distribution(robot.dof_rows(kin.AT), robot.dof_rows(g), robot.f_ref)
    if np.any(f_cal < robot.f_min) or np.any(f_cal > robot.f_max):
        raise PlantParameterError(
            f"calibration pretension f_cal = {np.round(f_cal, 3)} N violates the force limits "
            f"[{robot.f_min}, {robot.f_max}] N at the calibration pose"
        )
    delta = kin.l / (1.0 + f_cal / robot.k_c) - kin.l
    return Calibration(f_cal=f_cal, l_cal=kin.l, delta=delta, x_cal=x_cal)


def static_forces(
    robot: Robot, x: np.ndarray, L0: np.ndarray, model: str = "pulley"
) -> tuple[np.ndarray, Kinematics]:
    """Cable forces at rest, f = max(0, k_c (l / L0 - 1)) (Eq. 7, zero rates), and kinematics."""
    kin = inverse_kinematics(robot, x, model)
    return np.maximum(robot.k_c * (kin.l / L0 - 1.0), 0.0), kin


def _wrench_residual(
    robot: Robot,
    x: np.ndarray,
    L0: np.ndarray,
    model: str,
    extra_mass: float,
    extra_offset: np.ndarray,
    w_ext: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, Kinematics]:
    f, kin = static_forces(robot, x, L0, model)
    R = rotation_matrix(x[3:])
    g = robot.gravity_wrench(R, extra_mass, extra_offset)
    return kin.AT @ f + g + w_ext, f, kin


def static_equilibrium(
    robot: Robot,
    L0: np.ndarray,
    x_guess: np.ndarray | None = None,
    model: str = "pulley",
    *,
    extra_mass: float = 0.0,
    extra_offset: np.ndarray | None = None,
    w_ext: np.ndarray | None = None,
    tol: float = 1e-11,
    max_iter: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose x (r, Cardan phi) and forces f with A^T f + g + w_ext = 0 (Eq. 3) for unstrained
    lengths L0 of the (true) robot. Newton's method with the elastic stiffness
    dR/dx ~ -A^T diag(k_c / L0) A diag(I, E(phi)) (taut cables; the geometric part f du/dx, about
    f / l ~ 20 N/m against k_c / l ~ 36 kN/m, is left out, which only slows convergence).
    Raises PlantStateError if it does not converge to ``tol`` N; a residual that stalls below
    1000 ``tol`` (the round-off level of the cable forces of stiff cables) is accepted.

    A planar robot: only the free coordinates (x, y, rotation about z) move and only the rows of
    its degrees of freedom of Eq. 3 are solved (module docstring); ``x_guess`` must have its
    locked coordinates 0 (PlantParameterError otherwise) and the result has them 0."""
    x = np.zeros(6) if x_guess is None else np.array(x_guess, dtype=float)
    free = list(robot.dof_index) if robot.motion == "planar" else None
    if free is not None:
        check_locked(robot, x, "static equilibrium: initial pose")
    off = np.zeros(3) if extra_offset is None else np.asarray(extra_offset, float)
    we = np.zeros(6) if w_ext is None else np.asarray(w_ext, float)
    res = np.inf
    for _ in range(max_iter):
        res_v, f, kin = _wrench_residual(robot, x, L0, model, extra_mass, off, we)
        if free is not None:
            res_v = res_v[free]  # the plane takes the locked rows
        res = float(np.max(np.abs(res_v)))
        if res < tol:
            return x, f
        taut = f > 0.0
        if np.count_nonzero(taut) < robot.n:
            raise PlantStateError(
                f"static equilibrium: only {np.count_nonzero(taut)} cables taut at x = {x}"
            )
        kl = np.where(taut, robot.k_c / L0, 0.0)
        A = kin.AT.T
        Jl = -A.copy()
        Jl[:, 3:] = -A[:, 3:] @ angular_velocity_matrix(x[3:])
        K = (kin.AT * kl) @ Jl  # d(A^T f)/dx, elastic part
        try:
            if free is None:
                dx = np.linalg.solve(K, res_v)
            else:  # the free-free block: the locked coordinates stay 0
                dx = np.zeros(6)
                dx[free] = np.linalg.solve(K[np.ix_(free, free)], res_v)
        except np.linalg.LinAlgError:
            raise PlantStateError(f"static equilibrium: singular stiffness at x = {x}") from None
        # backtracking on the residual: a full Newton step from a pose with nearly slack cables
        # (e.g. a payload at initialization on a robot with model errors) can overshoot into a
        # pose where cables go slack; the full step is kept whenever it lowers the residual
        t = 1.0
        for _ in range(30):
            x_try = x - t * dx
            try:
                r_try = _wrench_residual(robot, x_try, L0, model, extra_mass, off, we)[0]
                if free is not None:
                    r_try = r_try[free]
            except ValueError:  # kinematics undefined there
                r_try = None
            # near the solution the residual is at round-off level and need not decrease
            if r_try is not None and (float(np.max(np.abs(r_try))) < res or res < 1e3 * tol):
                break
            t *= 0.5
        x = x_try
    res_v, f, _ = _wrench_residual(robot, x, L0, model, extra_mass, off, we)
    if free is not None:
        res_v = res_v[free]
    if float(np.max(np.abs(res_v))) < 1e3 * tol:
        return x, f
    slack = [i + 1 for i in np.flatnonzero(f <= 0.0)]
    raise PlantStateError(
        f"static equilibrium did not converge (residual {res:.3g} N after {max_iter} iterations)"
        + (
            f"; cable(s) {', '.join(map(str, slack))} slack there: the pose may lie outside the "
            "wrench-feasible workspace, where the taut cables cannot hold every degree of freedom"
            if slack
            else ""
        )
    )


def stiffness_matrix(robot: Robot, x: np.ndarray, L0: np.ndarray, model: str = "pulley"):
    """Elastic Cartesian stiffness K = A^T diag(k_c / L0) A (6 x 6, taut cables, about the platform
    origin, in [v; omega] coordinates), N/m, N, N m/rad. The drives are statically rigid (their
    PI velocity loop integrates any position error away), so they add no compliance. A planar
    robot's stiffness is its free block, ``K[np.ix_(robot.dof_index, robot.dof_index)]`` (the
    locked rows and columns of in-plane cables are 0)."""
    f, kin = static_forces(robot, x, L0, model)
    kl = np.where(f > 0.0, robot.k_c / L0, 0.0)
    return (kin.AT * kl) @ kin.AT.T


@dataclass(frozen=True)
class IKStatics:
    """Static result of the plain IK controller at a commanded pose (see ik_static_forces)."""

    x_cmd: np.ndarray
    x: np.ndarray
    f: np.ndarray
    mean: float
    p: float


def ik_static_forces(
    robot: Robot,
    errors: ModelErrors | None,
    x_cmd: np.ndarray,
    model: str = "pulley",
    *,
    extra_mass: float = 0.0,
    calib: Calibration | None = None,
) -> IKStatics:
    """Static cable forces of the true plant when the IK controller commands the nominal lengths
    l(x_cmd): L0 = l_nom(x_cmd) + delta_cal + e_zero, then the true equilibrium (Eq. 3).

    x_cmd: (6,) pose, or (3,) position at R = I; for a planar robot its pose (3,) [x, y, theta]
    (m, rad) or the spatial (6,) one with the locked coordinates 0 (PlantParameterError
    otherwise)."""
    errors = errors or ModelErrors()
    true = errors.true_robot(robot)
    _, dz = errors.arrays(robot.m)
    calib = calib or calibration(robot, model)
    x_cmd = np.asarray(x_cmd, dtype=float)
    if robot.motion == "planar" and x_cmd.shape == (robot.n,):
        x_cmd = robot.spatial_pose(x_cmd)  # a planar robot's pose [x, y, theta]
    elif x_cmd.shape == (3,):
        x_cmd = np.concatenate([x_cmd, np.zeros(3)])
    check_locked(robot, x_cmd, "ik_static_forces: x_cmd")
    L0 = inverse_kinematics(robot, x_cmd, model).l + calib.delta + dz
    x, f = static_equilibrium(true, L0, x_cmd, model, extra_mass=extra_mass)
    return IKStatics(x_cmd, x, f, float(np.mean(f)), violation_p(f, robot.f_min, robot.f_max))
