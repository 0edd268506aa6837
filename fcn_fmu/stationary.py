"""The stationary state of the FCN loop, from the statics alone (no simulation, no FMI).

In a stationary state the PID's input is zero, alpha = N^T Delta f = 0 (Eq. 14), and the cable
forces balance the platform wrench, A^T f + g = 0 (Eq. 3). With Eq. 13, alpha = 0 means
N^T f^^p = 0 (the positive factor ||f^|| / ||f^^p|| drops out), and that is the stationarity
condition of

.. math::

    \\min_{\\gamma} \\; \\phi(\\gamma) = \\frac{1}{p + 1} \\sum_{i=1}^m |\\hat f_i|^{p+1},
    \\qquad f = f_0 + N \\gamma, \\quad \\hat f = f - f_\\mathrm{ref} \\mathbf{1},

over the forces in equilibrium (f_0 a particular solution of Eq. 3, N the nullspace of A^T),
because grad phi = N^T f^^p. For a fixed p >= 1 the problem is strictly convex, so the state
is unique; p itself must be the one Eq. 12 gives for these forces, which fixes it. So FCN's
stationary forces are the forces in equilibrium closest to f_ref in the (p + 1)-norm: with the
forces within their limits (p = 1) the least-squares distribution, far beyond a limit nearly the
minimax one. They depend on the geometry, the wrench, f_ref, the limits and p_scale only: not on
the gains, the cable stiffness or length errors that the integral action removes.

Assumed: the controller's nullspace is the plant's (the nominal structure matrix is the true
one), and the loop is stable at that state (a limit cycle oscillates about it).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from cdpr.forces import limit_violation

from .algorithm import nullspace

__all__ = ["StationaryState", "stationary_forces", "GAMMA_RTOL", "P_XTOL", "PHI_RTOL", "RANK_RTOL"]


class StationaryState(NamedTuple):
    """FCN's stationary state: forces f (m,) N, Eq. 12's p there, f's mean (Eq. 20) N."""

    f: np.ndarray
    p: float
    f_mean: float


# Stopping rules (the bounds of tests/fcn_fmu/test_stationary_forces.py follow from them).
# Newton's method on gamma stops after a step of at most GAMMA_RTOL * max|f^| (N): it converges
# quadratically there, so the step left over is far smaller still. 1e-12 is about 10^4 times the
# rounding of f = f0 + N gamma itself (a few eps * max|f|, eps = 2.2e-16), so the rule is reached
# unless the Hessian's condition number exceeds ~10^3, where rounding, not the rule, is the limit.
GAMMA_RTOL = 1e-12
# Brent's method on p: |p - p*| <= P_XTOL + 4 eps p (scipy's brentq with rtol = 4 eps), a few
# hundred ulps of p, so p's own error adds to the forces' only ||df/dp|| * 1e-13 N.
P_XTOL = 1e-13
# The line search compares phi before and after a step only while the predicted decrease
# (Newton decrement^2, lambda^2 = -grad phi . step) exceeds PHI_RTOL * phi: phi's rounding is about
# m (p + 2) eps * phi, so smaller decreases cannot be seen and the full Newton step is taken (that
# close to the minimum, lambda^2 <= 1e-10 * phi means |step| ~ 1e-5 max|f^|, the quadratic phase).
PHI_RTOL = 1e-10
# A^T counts as rank deficient when its smallest singular value is at most RANK_RTOL times its
# largest, as the native controller's FCN_RANK_TOL (fcn_fmu/native/src/fcn_core.h): zero rows
# give exactly 0; over the IPAnema Mini's workspace the ratio stays above 1e-2.
RANK_RTOL = 1e-12


def _minimizer(
    f0: np.ndarray, N: np.ndarray, f_ref: float, p: float, gamma: np.ndarray
) -> np.ndarray:
    """argmin over gamma of sum |f0 + N gamma - f_ref|^(p+1), from ``gamma`` (updated in place):
    Newton's method with a backtracking (Armijo) line search (phi is convex), stopped after a
    step of at most GAMMA_RTOL * max|f^|; the forces scaled by max |f^| against overflow."""

    def phi(g: np.ndarray, scale: float) -> float:
        return float(np.sum(np.abs((f0 + N @ g - f_ref) / scale) ** (p + 1.0)))

    for _ in range(100):
        f_hat = f0 + N @ gamma - f_ref
        scale = max(float(np.max(np.abs(f_hat))), 1e-300)
        x = f_hat / scale
        grad = N.T @ (np.sign(x) * np.abs(x) ** p)  # grad phi * scale / (p + 1)
        hess = N.T @ (p * np.abs(x)[:, None] ** (p - 1.0) * N) + 1e-14 * np.eye(N.shape[1])
        step = -np.linalg.solve(hess, grad) * scale
        t, phi0 = 1.0, phi(gamma, scale)
        decrease = -(p + 1.0) * float(grad @ step) / scale  # lambda^2 >= 0 (hess is SPD)
        if decrease > PHI_RTOL * phi0:
            while t > 1e-8 and phi(gamma + t * step, scale) > phi0 - 1e-4 * t * decrease:
                t *= 0.5
        gamma += t * step
        if t * np.max(np.abs(step)) <= GAMMA_RTOL * scale:
            break
    return f0 + N @ gamma


def stationary_forces(
    AT: np.ndarray,
    g: np.ndarray,
    f_ref: float,
    f_min: float,
    f_max: float,
    p_scale: float,
) -> StationaryState:
    """The forces at which FCN's alpha (Algorithm 2) is zero while they balance g (Eq. 3).

    Parameters
    ----------
    AT : (n, m) structure matrix A^T at the pose (Eq. 2): the robot's rows of the spatial A^T
        (:meth:`cdpr.Robot.dof_rows`; n = 6, or 3 for a planar robot, whose spatial A^T has
        zero rows), m > n and of rank n.
    g : (n,) platform wrench, N and N m (A^T f + g = 0; e.g. :meth:`cdpr.Robot.gravity_wrench`).
    f_ref, f_min, f_max : force level and limits, N (Eqs. 4, 9).
    p_scale : slope of Eq. 12, 1/N.

    Returns
    -------
    StationaryState
        The minimizer of the module docstring's phi with p consistent with Eq. 12: for p held
        fixed the minimizer f(p) is unique; p = Eq. 12's p(f(p)) is solved by Brent's method
        on [1, q], q doubled from p(f(1)) until p(f(q)) < q (p(f(.)) is bounded).
    """
    AT = np.asarray(AT, dtype=float)
    g = np.asarray(g, dtype=float)
    if AT.ndim != 2 or g.shape != (AT.shape[0],):  # n = 6 (spatial) or 3 (planar) rows
        raise ValueError(f"need A^T of shape (n, m) and g of shape (n,), got {AT.shape}, {g.shape}")
    n, m = AT.shape
    if m <= n:
        raise ValueError(f"A^T must have more columns (cables) than rows, got shape {AT.shape}")
    # rank n: a spatial A^T of a planar robot (zero rows z, a, b) has rank 3 and a nullspace of
    # dimension m - 3, not m - 6; the QR basis of nullspace() would be wrong, so refuse it.
    # RANK_RTOL: a singular value below it relative to the largest is rounding of zero
    # (Eq. 2's entries are O(1) to O(|b|), computed to a few eps).
    sigma = np.linalg.svd(AT, compute_uv=False)
    if not sigma[-1] > RANK_RTOL * sigma[0]:
        raise ValueError(
            f"A^T ({n} x {m}) has rank < {n} (smallest singular value {sigma[-1]:.3g}, largest "
            f"{sigma[0]:.3g}): pass the robot's rows of the spatial A^T (Robot.dof_rows, 3 rows "
            "for a planar robot), or the pose is singular"
        )
    f0, *_ = np.linalg.lstsq(AT, -g, rcond=None)
    if np.max(np.abs(AT @ f0 + g)) > 1e-9 * max(1.0, float(np.max(np.abs(g)))):
        raise ValueError("no cable forces balance g at this pose (A^T has rank < n)")
    N = nullspace(AT)
    gamma = np.zeros(N.shape[1])  # warm start: Brent's method asks for nearby p

    def p_of(p: float) -> float:
        f = _minimizer(f0, N, f_ref, p, gamma)
        return 1.0 + p_scale * float(limit_violation(f, f_min, f_max))

    p_hi = p_of(1.0)
    if p_hi == 1.0:
        p = 1.0
    else:
        # p_of is bounded, so doubling the upper end brackets a root of p_of(q) - q
        while p_of(p_hi) >= p_hi:
            if p_hi > 1e4:
                raise ValueError(f"no consistent p of Eq. 12 below {p_hi:g}")
            p_hi *= 2.0
        p = brentq(lambda q: p_of(q) - q, 1.0, p_hi, xtol=P_XTOL, rtol=4.0 * np.finfo(float).eps)
    f = _minimizer(f0, N, f_ref, p, gamma)
    return StationaryState(f, float(p), float(np.mean(f)))
