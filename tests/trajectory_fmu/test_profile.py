"""trajectory_fmu.profile: the sin^2 point-to-point motion, without FMI."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectory_fmu.profile import (
    PHASE_ACCELERATING,
    PHASE_CRUISING,
    PHASE_DECELERATING,
    PHASE_REST,
    PHASE_STOPPED,
    PointToPoint,
    acceleration_distance,
)

R3 = np.array([-0.140, 0.150, -0.035, 0.0, 0.0, 0.0])


def test_acceleration_distance_to_1_m_per_s_at_27() -> None:
    motion = PointToPoint(np.zeros(6), R3, v_max=1.0, a_max=27.0)
    s_acc, sd, _, _ = motion.path(motion.phase_times[1])
    assert acceleration_distance(1.0, 27.0) == pytest.approx(1.0 / 27.0, rel=1e-15)
    assert s_acc == pytest.approx(1.0 / 27.0, rel=1e-12)  # 37.04 mm
    assert sd == pytest.approx(1.0, rel=1e-12)
    assert motion.t_acc == pytest.approx(2.0 / 27.0, rel=1e-12)
    # Lower bound of any profile with |a| <= 27: constant acceleration, v^2 / (2 a) = 18.5 mm.
    assert s_acc > 1.0 / 54.0


def test_paper_trajectory_3_timeline() -> None:
    motion = PointToPoint(np.zeros(6), R3, v_max=1.0, t_start=0.1)
    length = float(np.linalg.norm(R3[:3]))
    assert motion.length == pytest.approx(length)
    assert motion.v_peak == 1.0
    assert motion.t_end == pytest.approx(0.1 + length / 1.0 + 2.0 / 27.0, rel=1e-12)
    phases = [motion.path(t)[3] for t in np.linspace(0.0, 0.6, 601)]
    # Each phase appears once, in order.
    assert [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] == [0, 1, 2, 3, 4]


def test_short_motion_does_not_reach_v_max() -> None:
    goal = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.1])
    motion = PointToPoint(np.zeros(6), goal, v_max=1.0, a_max=27.0)
    assert 2 * acceleration_distance(1.0) > 0.02  # too short for 1 m/s
    assert motion.v_peak == pytest.approx(math.sqrt(0.02 * 27.0 / 2.0))
    assert motion.t_cruise == 0.0
    times = np.linspace(-0.01, motion.t_end + 0.01, 2001)
    samples = [motion.sample(t) for t in times]
    assert PHASE_CRUISING not in {s.phase for s in samples}
    assert max(s.sd for s in samples) == pytest.approx(motion.v_peak, rel=1e-6)
    np.testing.assert_array_equal(samples[-1].x, goal)


def test_pose_on_the_line_with_linear_cardan_interpolation() -> None:
    start = np.array([0.1, -0.2, 0.3, 0.0, 0.1, -0.2])
    goal = np.array([0.3, 0.0, 0.2, 0.2, -0.1, 0.4])
    motion = PointToPoint(start, goal, v_max=0.5)
    for t in np.linspace(0.0, motion.t_end, 37):
        sample = motion.sample(t)
        fraction = sample.s / motion.length
        np.testing.assert_allclose(sample.x, start + fraction * (goal - start), atol=1e-15)
    np.testing.assert_array_equal(motion.pose(-1.0), start)
    np.testing.assert_array_equal(motion.pose(motion.t_end), goal)
    np.testing.assert_array_equal(motion.pose(motion.t_end + 5.0), goal)


def test_zero_length_motion_goes_from_rest_to_stopped() -> None:
    x = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    motion = PointToPoint(x, x, v_max=1.0, t_start=0.5)
    assert motion.path(0.49)[3] == PHASE_REST
    assert motion.path(0.5)[3] == PHASE_STOPPED
    np.testing.assert_array_equal(motion.pose(1.0), x)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"v_max": 0.0},
        {"v_max": -1.0},
        {"v_max": math.nan},
        {"a_max": 0.0},
        {"t_start": math.inf},
        {"x_goal": np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0])},  # pure rotation
        {"x_goal": np.array([math.nan, 0.0, 0.0, 0.0, 0.0, 0.0])},
        {"x_goal": np.zeros(3)},
    ],
)
def test_invalid_parameters_are_rejected(kwargs: dict) -> None:
    args = {"x_start": np.zeros(6), "x_goal": R3, "v_max": 1.0} | kwargs
    with pytest.raises(ValueError):
        PointToPoint(**args)


def _check_motion(motion: PointToPoint, n: int = 2001) -> None:
    """Bounds, end points, monotone phases, and derivatives consistent with s."""
    t = np.linspace(motion.t_start - 0.05, motion.t_end + 0.05, n)
    path = np.array([motion.path(ti)[:3] for ti in t])
    phases = np.array([motion.path(ti)[3] for ti in t])
    s, sd, sdd = path.T
    assert np.all(sd >= 0.0) and np.all(sd <= motion.v_max * (1 + 1e-12))
    assert np.all(np.abs(sdd) <= motion.a_max * (1 + 1e-12))
    assert np.all(np.diff(s) >= -1e-15) and np.all(np.diff(phases) >= 0)
    assert s[0] == 0.0 and s[-1] == motion.length
    assert phases[0] == PHASE_REST and phases[-1] == PHASE_STOPPED
    if motion.length > 0.0:
        # The peak acceleration is attained mid-pulse (the profile is not needlessly slow).
        mid = motion.t_start + 0.5 * motion.t_acc
        assert motion.path(mid)[2] == pytest.approx(motion.a_max, rel=1e-12)
        # s, sd, sdd are each the integral of the next (trapezoid rule, error <= dt^3/12 max|f''|
        # per interval with jerk a pi / T and its derivative a 2 pi^2 / T^2): consistent and
        # continuous.
        dt = t[1] - t[0]
        w = math.pi / motion.t_acc
        tol_s = 2.0 * dt**3 / 12.0 * motion.a_max * w + 1e-14
        tol_sd = 2.0 * dt**3 / 12.0 * motion.a_max * 2.0 * w * w + 1e-12
        np.testing.assert_allclose(np.diff(s), 0.5 * (sd[1:] + sd[:-1]) * dt, rtol=0, atol=tol_s)
        np.testing.assert_allclose(
            np.diff(sd), 0.5 * (sdd[1:] + sdd[:-1]) * dt, rtol=0, atol=tol_sd
        )


def test_continuity_at_the_phase_boundaries() -> None:
    motion = PointToPoint(np.zeros(6), R3, v_max=1.0, t_start=0.2)
    eps = 1e-9
    for boundary in motion.phase_times:
        before, after = motion.path(boundary - eps), motion.path(boundary + eps)
        assert after[0] - before[0] == pytest.approx(0.0, abs=2 * eps * 1.0 + 1e-15)  # s
        assert after[1] - before[1] == pytest.approx(0.0, abs=1e-6)  # speed
        assert after[2] - before[2] == pytest.approx(0.0, abs=1e-5)  # acceleration
    _check_motion(motion)
    assert {motion.path(t)[3] for t in np.linspace(0.0, 1.0, 1001)} == {
        PHASE_REST,
        PHASE_ACCELERATING,
        PHASE_CRUISING,
        PHASE_DECELERATING,
        PHASE_STOPPED,
    }


@settings(max_examples=25, deadline=None)
@given(
    goal=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    v_max=st.floats(0.01, 2.0),
    a_max=st.floats(1.0, 60.0),
    t_start=st.floats(0.0, 0.2),
)
def test_random_motions_respect_the_limits(goal, v_max, a_max, t_start) -> None:
    x_goal = np.array([*goal, 0.0, 0.0, 0.0])
    if np.linalg.norm(x_goal[:3]) < 1e-6:
        x_goal[0] = 1e-3
    motion = PointToPoint(np.zeros(6), x_goal, v_max=v_max, a_max=a_max, t_start=t_start)
    _check_motion(motion)
