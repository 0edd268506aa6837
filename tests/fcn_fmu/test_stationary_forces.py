"""FCN's stationary state from the statics (fcn_fmu.stationary)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr import POSITIONS, ipanema_mini
from cdpr.forces import P_SCALE_PAPER, violation_p
from cdpr.kinematics import inverse_kinematics
from fcn_fmu.algorithm import force_correction, nullspace
from fcn_fmu.stationary import stationary_forces

ROBOT = ipanema_mini()
LIMITS = (ROBOT.f_ref, ROBOT.f_min, ROBOT.f_max, P_SCALE_PAPER)


def _pose(name: str, mass: float) -> tuple[np.ndarray, np.ndarray]:
    x = np.concatenate([np.asarray(POSITIONS[name], dtype=float), np.zeros(3)])
    return inverse_kinematics(ROBOT, x).AT, ROBOT.gravity_wrench(np.eye(3), mass)


@pytest.mark.parametrize("name", ["r0", "r1", "r2", "r3"])
@pytest.mark.parametrize("mass", [0.0, 2.916])
def test_alpha_is_zero_in_equilibrium_with_its_own_p(name: str, mass: float) -> None:
    AT, g = _pose(name, mass)
    s = stationary_forces(AT, g, *LIMITS)
    np.testing.assert_allclose(AT @ s.f, -g, atol=1e-9)
    alpha, _, p = force_correction(s.f, nullspace(AT), *LIMITS)
    assert np.max(np.abs(alpha)) < 1e-8
    assert p == pytest.approx(s.p, abs=1e-8)
    assert s.p == pytest.approx(violation_p(s.f, ROBOT.f_min, ROBOT.f_max), abs=1e-8)
    assert s.f_mean == pytest.approx(np.mean(s.f))


def test_within_the_limits_it_is_the_least_squares_distribution() -> None:
    """p = 1 (r0): the forces in equilibrium closest to f_ref 1, f0 + N N^T (f_ref 1 - f0)."""
    AT, g = _pose("r0", 0.0)
    s = stationary_forces(AT, g, *LIMITS)
    f0 = np.linalg.pinv(AT) @ -g
    N = nullspace(AT)
    np.testing.assert_allclose(s.f, f0 + N @ (N.T @ (ROBOT.f_ref - f0)), atol=1e-9)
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

    def phi(f: np.ndarray) -> float:
        return float(np.sum(np.abs((f - ROBOT.f_ref) / scale) ** (s.p + 1.0)))

    assert phi(other) >= phi(s.f) * (1.0 - 1e-12)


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
