"""FCN's stationary state from the statics (fcn_fmu.stationary)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr import POSITIONS, ipanema_mini
from cdpr.forces import P_SCALE_PAPER, violation_p
from cdpr.kinematics import inverse_kinematics
from fcn_fmu.algorithm import force_correction, nullspace
from fcn_fmu.stationary import GAMMA_RTOL, P_XTOL, StationaryState, stationary_forces

ROBOT = ipanema_mini()
LIMITS = (ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER)
EPS = float(np.finfo(float).eps)


def _pose(name: str, mass: float) -> tuple[np.ndarray, np.ndarray]:
    x = np.concatenate([np.asarray(POSITIONS[name], dtype=float), np.zeros(3)])
    return inverse_kinematics(ROBOT, x).AT, ROBOT.gravity_wrench(np.eye(3), mass)


class _Bounds(NamedTuple):
    """What stationary_forces' stopping rules promise at a state, from its conditioning."""

    residual: float  # |A^T f + g|_inf, N
    f_err: float  # |f - f*|_inf, N: distance from the exact state f*
    p_err: float  # |p(f) - p|: Eq. 12's p of the returned f against the returned p
    alpha: float  # |alpha(f)|_inf, N


def _bounds(AT: np.ndarray, g: np.ndarray, s: StationaryState) -> _Bounds:
    """First-order error bounds of a computed stationary state, from the solver's stopping rules
    (fcn_fmu.stationary: Newton stops after a step <= GAMMA_RTOL max|f^|, Brent's method on p
    within P_XTOL + 4 eps p) and the sensitivities of the problem at that state."""
    m, k = AT.shape[1], AT.shape[1] - AT.shape[0]
    p_scale = LIMITS[3]
    N = nullspace(AT)
    f_hat = s.f - ROBOT.f_ref
    scale = float(np.max(np.abs(f_hat)))
    x = f_hat / scale
    xp = np.sign(x) * np.abs(x) ** s.p
    xp_log = np.where(x == 0.0, 0.0, xp * np.log(np.abs(np.where(x == 0.0, 1.0, x))))
    D = np.abs(x) ** (s.p - 1.0)
    H = N.T @ (D[:, None] * N)  # (Hessian of phi) * scale^2 / ((p + 1) p), SPD
    # df/dp at fixed equilibrium: N^T x^p = 0 differentiated in p, p N^T D N dgamma/scale +
    # N^T (x^p ln|x|) dp = 0 (the condition is homogeneous in scale, which stays fixed).
    df_dp = float(np.max(np.abs(N @ np.linalg.solve(H, N.T @ xp_log)))) * scale / s.p
    dp = P_XTOL + 4.0 * EPS * s.p  # brentq: |p - p*| <= xtol + rtol |p*|
    # Newton: the last step, of at most GAMMA_RTOL * scale in gamma (inf-norm; sqrt(k) for the
    # 2-norm and |N|_2 = 1), leaves a quadratically smaller error; rounding of f = f0 + N gamma
    # adds (k + 1) eps (|f0| + |N||gamma|) <= (k + 1) eps (1 + sqrt(k)) * 2 max|f| roughly.
    f_newton = np.sqrt(k) * GAMMA_RTOL * scale + 2.0 * (k + 1) * (1.0 + np.sqrt(k)) * EPS * float(
        np.max(np.abs(s.f))
    )
    f_err = f_newton + df_dp * dp
    # Eq. 12 is 1-Lipschitz in f (max norm) times p_scale: p(f) - p = [p(f(p)) - p(f(p*))] -
    # (p - p*), plus the rounding of 1 + p_scale v.
    p_err = p_scale * f_err + dp + 2.0 * EPS * s.p
    # alpha = -c N^T x^p(f), c = |f^| / |x^p|; at the state N^T x^p = 0, so to first order in
    # df: d alpha = -c N^T (p D df / scale + x^p ln|x| dp(f)), with |dp(f)| <= p_scale |df|_inf
    # (Eq. 12, also at a tie of two cables), plus the rounding of the dot products N^T Delta f
    # (m eps |Delta f|_1 <= m eps sqrt(m) |f^|_2).
    c = float(np.linalg.norm(f_hat) / np.linalg.norm(xp))
    a_f = c * s.p / scale * float(np.max(np.abs(N.T * D).sum(axis=1)))
    a_p = c * float(np.max(np.abs(N.T @ xp_log))) * p_scale
    alpha = (
        (a_f + a_p) * f_err
        + a_p / p_scale * dp
        + m * np.sqrt(m) * EPS * float(np.linalg.norm(f_hat))
    )
    # A^T f + g: backward-stable lstsq for f0 and Householder N (|A^T N| ~ m eps |A^T|), then the
    # product: a few (here 4) times m eps (|A^T| |f| + |g|) per row.
    residual = 4.0 * m * EPS * float(np.max(np.abs(AT) @ np.abs(s.f) + np.abs(g)))
    return _Bounds(residual, f_err, p_err, alpha)


@pytest.mark.parametrize("name", ["r0", "r1", "r2", "r3"])
@pytest.mark.parametrize("mass", [0.0, 2.916])
def test_alpha_is_zero_in_equilibrium_with_its_own_p(name: str, mass: float) -> None:
    """alpha vanishes up to what the solver's stopping rules and the state's sensitivities allow
    (_bounds: ~1e-10 N here, set by Newton's GAMMA_RTOL; rounding alone is ~1e-14 N)."""
    AT, g = _pose(name, mass)
    s = stationary_forces(AT, g, *LIMITS)
    b = _bounds(AT, g, s)
    np.testing.assert_allclose(AT @ s.f, -g, rtol=0.0, atol=b.residual)
    alpha, _, p = force_correction(s.f, nullspace(AT), *LIMITS)
    assert np.max(np.abs(alpha)) <= b.alpha
    assert abs(p - s.p) <= b.p_err
    assert abs(s.p - violation_p(s.f, ROBOT.f_min, ROBOT.f_max)) <= b.p_err
    assert s.f_mean == float(np.mean(s.f))  # the same numpy call on the same array


def test_within_the_limits_it_is_the_least_squares_distribution() -> None:
    """p = 1 (r0): the forces in equilibrium closest to f_ref 1, f0 + N N^T (f_ref 1 - f0)."""
    AT, g = _pose("r0", 0.0)
    s = stationary_forces(AT, g, *LIMITS)
    f0 = np.linalg.pinv(AT) @ -g
    N = nullspace(AT)
    # p = 1: phi is quadratic and Newton's first step lands on the minimum, so s.f is within
    # _bounds' f_err (GAMMA_RTOL * max|f^| plus rounding) of it; the closed form's own rounding
    # is a few m eps max|f| (pinv is backward stable, |N| <= 1).
    tol = _bounds(AT, g, s).f_err + 4.0 * len(f0) * EPS * float(np.max(np.abs(s.f)))
    np.testing.assert_allclose(s.f, f0 + N @ (N.T @ (ROBOT.f_ref - f0)), rtol=0.0, atol=tol)
    assert s.p == 1.0


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2))
def test_no_other_equilibrium_is_closer_in_the_p_plus_1_norm(step: list[float]) -> None:
    """Beyond a limit (r1 with the weight, p about 15): the state minimizes sum |f^|^(p+1) on
    the equilibrium plane for its p."""
    AT, g = _pose("r1", 2.916)
    s = stationary_forces(AT, g, *LIMITS)
    other = s.f + nullspace(AT) @ np.asarray(step)
    scale = np.max(np.abs(s.f - ROBOT.f_ref))
    m_eps = len(s.f) * EPS

    def phi(f: np.ndarray) -> float:
        return float(np.sum(np.abs((f - ROBOT.f_ref) / scale) ** (s.p + 1.0)))

    # Slack: phi's rounding. Summing m positive terms: m eps phi. Each term's f carries ~eps |f|
    # (both s.f and other = s.f + N step are rounded), and |d phi / d f_i| <= (p + 1) / scale:
    # 2 m (p + 1) eps max|f| / scale. s.f's distance from the true minimum (~GAMMA_RTOL * scale)
    # raises phi(s.f) only to second order, ~(p + 1) p GAMMA_RTOL^2 m, negligible.
    slack = m_eps * phi(s.f) + 2.0 * (s.p + 1.0) * m_eps * float(np.max(np.abs(s.f))) / scale
    assert phi(other) >= phi(s.f) - slack


def test_bad_shapes_and_rank_are_named() -> None:
    AT, g = _pose("r0", 0.0)
    with pytest.raises(ValueError, match="shape"):
        stationary_forces(AT[:5], g, *LIMITS)
    with pytest.raises(ValueError, match="rank"):
        AT_def = AT.copy()
        AT_def[5] = AT_def[4]  # two equal rows: no force balances a moment about this axis
        g_bad = g.copy()
        g_bad[5] = 1.0
        stationary_forces(AT_def, g_bad, *LIMITS)
