"""Force measures of Fabritius et al. shared by the controllers, the plant and the experiments.

One place for Eq. 12's force limit violation p and Eq. 20's mean force, so the FCN controller,
the MPC baseline, the plant's statics and the reports all measure the same thing; and the force
distribution of Eq. 3 nearest to f_ref (the IK pretension the plant is calibrated to at home,
the controllers' start values) with the acceleration its slack allows. Not in
:mod:`cdpr.check`: the controller FMUs import this module, and ``cdpr.check`` brings
``cdpr.workspace`` and with it scipy.optimize and scipy.spatial, whose modules crashed a C
host's Py_FinalizeEx in the FMU's interpreter (heap corruption in scipy's _uarray at exit;
tests/third_party/test_c_host.py).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit
from .kinematics import inverse_kinematics
from .pose import rotation_matrix
from .robot import Robot

__all__ = [
    "P_SCALE_PAPER",
    "limit_violation",
    "limit_violation_kernel",
    "violation_p",
    "mean_force",
    "mean_force_kernel",
    "reference_distribution",
    "home_pretension",
    "followable_acceleration",
]

P_SCALE_PAPER = 2.0
"""Section 4.1's slope p_scale = 2 of Eq. 12, 1/N."""


@njit
def limit_violation_kernel(f: np.ndarray, f_min: float, f_max: float) -> float:
    """Kernel of :func:`limit_violation` for one sample f (m,): max{0, max(f - f_max),
    max(f_min - f)}, N."""
    hi, lo = f[0], f[0]
    for i in range(1, f.shape[0]):
        hi = max(hi, f[i])
        lo = min(lo, f[i])
    return max(0.0, hi - f_max, f_min - lo)


def limit_violation(f: np.ndarray, f_min: float, f_max: float) -> np.ndarray | float:
    """Largest violation of the force limits (Eq. 4), N.

    .. math:: \\max\\{0, \\max_i (f_i - f_{max}), \\max_i (f_{min} - f_i)\\}

    Parameters
    ----------
    f : cable forces, N: shape (m,), or (k, m) for k samples.
    f_min, f_max : force limits, N.

    Returns
    -------
    A float for one sample, an array of k values for k samples.
    """
    f = np.ascontiguousarray(f, dtype=np.float64)
    if f.size == 0:
        raise ValueError("limit_violation: no cable forces given")
    if f.ndim == 1:
        return float(limit_violation_kernel(f, float(f_min), float(f_max)))
    return np.maximum(0.0, np.maximum(f.max(axis=1) - f_max, f_min - f.min(axis=1)))


def violation_p(
    f: np.ndarray, f_min: float, f_max: float, p_scale: float = P_SCALE_PAPER
) -> np.ndarray | float:
    """Eq. 12: the force limit violation measure p (1 when all forces are feasible).

    .. math:: p = 1 + p_{scale} \\max\\{0, \\max_i (f_i - f_{max}), \\max_i (f_{min} - f_i)\\}

    Parameters
    ----------
    f : cable forces, N: shape (m,), or (k, m) for k samples.
    f_min, f_max : force limits, N.
    p_scale : slope, 1/N (the paper's 2 by default).

    Returns
    -------
    p: a float for one sample, an array of k values for k samples.
    """
    return 1.0 + p_scale * limit_violation(f, f_min, f_max)


@njit
def mean_force_kernel(f: np.ndarray) -> float:
    """Kernel of :func:`mean_force` for one sample f (m,): (1/m) sum_i f_i, N (summed in order)."""
    total = 0.0
    for i in range(f.shape[0]):
        total += f[i]
    return total / f.shape[0]


def mean_force(f: np.ndarray) -> np.ndarray | float:
    """Eq. 20: the average cable force f_bar = (1/m) sum_i f_i, N.

    Parameters
    ----------
    f : cable forces, N: shape (m,), or (k, m) for k samples.

    Returns
    -------
    A float for one sample, an array of k values for k samples.
    """
    f = np.ascontiguousarray(f, dtype=np.float64)
    if f.ndim == 1:
        return float(mean_force_kernel(f))
    return f.mean(axis=1)


def reference_distribution(AT: np.ndarray, g: np.ndarray, f_ref: float) -> np.ndarray:
    """The solution of Eq. 3 (A^T f + g = 0) nearest to f_ref 1 in the 2-norm (Eq. 5 with the
    nullspace part that minimizes ||f - f_ref 1||): f = f_ref 1 - A^{T+} (A^T f_ref 1 + g).

    The pretension a position-controlled (IK) robot is calibrated to at a pose; it ignores the
    force limits (compare with f_min, f_max). AT : (n, m); g : (n,), N and N m. Returns (m,), N.
    """
    AT = np.asarray(AT, dtype=float)
    ones = np.full(AT.shape[1], float(f_ref))
    return ones - np.linalg.pinv(AT) @ (AT @ ones + np.asarray(g, dtype=float))


def home_pretension(robot: Robot, model: str = "pulley") -> np.ndarray:
    """The IK pretension at home (m,), N: :func:`reference_distribution` of the robot's degrees
    of freedom at ``robot.home`` under its weight, the forces the plant's drives are calibrated
    to there (:func:`plant_fmu.statics.calibration`) and so the forces a loop starts with. The
    controllers' start values of their force inputs, so that a master that feeds start values
    before the first exchange feeds the plant's forces. Raises ValueError if the cable model is
    undefined at home."""
    x = robot.spatial_pose(robot.home)
    kin = inverse_kinematics(robot, x, model)
    g = robot.dof_rows(robot.gravity_wrench(rotation_matrix(x[3:])))
    return reference_distribution(robot.dof_rows(kin.AT), g, robot.f_ref)


def followable_acceleration(
    robot: Robot, direction: np.ndarray, a_cap: float = math.inf, model: str = "pulley"
) -> float:
    """The platform acceleration (m/s^2) along the unit ``direction`` (6,) from rest at home that
    half the force slack of the home pretension allows, at most ``a_cap``.

    The forces at home f* (:func:`home_pretension`) plus the least-norm change
    du = (A^T)^+ M a d (Eq. 6 at rest, on the robot's degrees of freedom) keep half of
    min(f* - f_min, f_max - f*) on every cable. A motion asking more saturates or slackens
    cables whatever the controller does (a trajectory's a_max should stay below it)."""
    x = robot.spatial_pose(robot.home)
    R = rotation_matrix(x[3:])
    idx = list(robot.dof_index)
    AT = robot.dof_rows(inverse_kinematics(robot, x, model).AT)
    M = robot.mass_matrix(R)[np.ix_(idx, idx)]
    du = np.abs(np.linalg.pinv(AT) @ (M @ robot.dof_rows(np.asarray(direction, dtype=float))))
    f_star = home_pretension(robot, model)
    slack = np.minimum(f_star - robot.f_min, robot.f_max - f_star)
    with np.errstate(divide="ignore"):
        limit = np.where(du > 0.0, 0.5 * slack / du, np.inf)
    return float(min(a_cap, limit.min()))
