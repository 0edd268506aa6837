"""The FCN controller's fault supervisor (fcn_fmu.supervisor): each detector fires on its fault
and stays quiet without one, each reaction, the limits of Delta l with anti-windup, recovery.

The plant here is the quasi-static elastic one of tests/fcn_fmu/test_algorithm.py: at a fixed
pose, f = f0 - k_c / l (l_cmd - l), with f0 the equilibrium forces of the IK lengths. It closes
the FCN loop exactly (no dynamics), so a run is a few thousand cheap cycles and every fault is
injected into the reading the controller gets.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdpr import inverse_kinematics, ipanema_mini
from fcn_fmu.algorithm import FcnController
from fcn_fmu.supervisor import (
    FROZEN,
    JUMP,
    LOST,
    RANGE,
    FaultError,
    SupervisorParams,
    cause_names,
)

ROBOT = ipanema_mini()
T = ROBOT.cycle_time
X = np.array([0.05, -0.03, 0.02, 0.0, 0.0, 0.0])
KIN = inverse_kinematics(ROBOT, X, "pulley")
_AT_PINV = np.linalg.pinv(KIN.AT)
_G = ROBOT.gravity_wrench(np.eye(3))
# equilibrium forces at the IK lengths, spread so that FCN has work to do (p > 1 at the start)
F0 = np.linspace(12.0, 24.0, 8)
F0 = F0 - _AT_PINV @ (KIN.AT @ F0 + _G)
L_HOME = inverse_kinematics(ROBOT, ROBOT.spatial_pose(ROBOT.home), "pulley").l
DEFAULTS = SupervisorParams.defaults(ROBOT, L_HOME)
# Delta l is read back as l_cmd - l with l ~ 0.8 m: exact to a few ulps of l
DL_ATOL = 4 * np.finfo(float).eps * KIN.l.max()


def _true_force(l_cmd: np.ndarray) -> np.ndarray:
    return F0 - ROBOT.k_c / KIN.l * (l_cmd - KIN.l)


def _run(n: int, sensor=None, sup: SupervisorParams = DEFAULTS, valid=None, x=None):
    """n cycles of the loop; ``sensor(k, f_true, f_last)`` gives the reading of cycle k,
    ``valid(k)`` f_valid, ``x(k)`` the pose (default X). Returns the outputs and the true
    forces the controller's commands produced."""
    ctrl = FcnController(ROBOT, supervisor=sup, K_d=0.0)  # no dynamics: no derivative needed
    f_true = F0.copy()
    reading = f_true.copy()
    outs, forces = [], []
    for k in range(n):
        reading = f_true.copy() if sensor is None else sensor(k, f_true, reading)
        o = ctrl.step(
            X if x is None else x(k), reading, f_valid=True if valid is None else valid(k)
        )
        f_true = _true_force(o.l_cmd)
        outs.append(o)
        forces.append(f_true)
    return outs, np.array(forces)


def _first(outs, bit: int) -> int | None:
    return next((k for k, o in enumerate(outs) if o.fault & bit), None)


def _dl(outs) -> np.ndarray:
    return np.array([o.l_cmd - KIN.l for o in outs])


# --- fault-free: nothing fires, and the cycle is the unsupervised one bit for bit ------------


def test_fault_free_loop_is_quiet_and_bit_identical_to_the_unsupervised_cycle():
    outs, _ = _run(1500)
    assert all(o.fault == 0 and o.fault_cable == 0 and o.fcn_active for o in outs)
    assert not any(o.limited for o in outs)
    assert outs[-1].p == 1.0  # FCN did its work: the forces came into the limits
    bare, _ = _run(1500, sup=SupervisorParams.inactive())
    for a, b in zip(outs, bare, strict=True):
        np.testing.assert_array_equal(a.l_cmd, b.l_cmd)
        np.testing.assert_array_equal(a.beta, b.beta)


def test_a_quiet_sensor_at_rest_is_not_frozen():
    """A converged loop at rest repeats its readings bit for bit, but nothing is commanded:
    no evidence of a frozen sensor (the commanded lengths do not move)."""
    outs, _ = _run(3000, sensor=lambda k, f, last: np.round(f, 3))  # a 1 mN quantizer
    assert _first(outs, FROZEN) is None


# --- each detector --------------------------------------------------------------------------


@pytest.mark.parametrize(("value", "cable"), [(-6.0, 3), (100.0, 5), (250.0, 1)])
def test_range_fires_in_the_cycle_of_the_reading(value, cable):
    def sensor(k, f, last):
        r = f.copy()
        if k >= 200:
            r[cable - 1] = value
        return r

    outs, _ = _run(260, sensor)
    assert _first(outs, RANGE) == 200
    assert outs[200].fault_cable == cable
    assert outs[200].event == 1 and outs[200].event_cable == cable  # fault -> fallback


def test_jump_fires_at_a_dead_sensor_and_frozen_holds_the_fault():
    """The jump to 0 N is seen in its cycle; the constant 0 N after it, while the fallback
    winds the cables back to the IK lengths, is a frozen reading until the sensor is back."""

    def sensor(k, f, last):
        r = f.copy()
        if 300 <= k < 500:
            r[2] = 0.0  # the wire of cable 3 broken for 0.2 s
        return r

    outs, _ = _run(1300, sensor)
    assert _first(outs, JUMP) == 300 and outs[300].fault_cable == 3
    assert outs[301].fault & JUMP == 0  # an event, not a state
    k = _first(outs, FROZEN)
    assert k is not None and k < 350
    assert all(o.fault & FROZEN for o in outs[k:500])
    assert all(o.fault == 0 for o in outs[501:])  # the reading came back


def test_frozen_fires_while_the_cable_is_wound_and_not_at_rest():
    """A reading stuck at its last value: detected once the commanded length moved enough to
    change the force by df_frozen, after n_frozen identical readings."""

    def sensor(k, f, last):
        r = f.copy()
        if k >= 5:  # stuck from the 6th cycle, while FCN still corrects (forces beyond limits)
            r[0] = last[0]
        return r

    outs, _ = _run(200, sensor)
    k = _first(outs, FROZEN)
    assert k is not None and DEFAULTS.n_frozen + 5 - 1 <= k <= 5 + 50  # within 50 ms
    assert outs[k].fault_cable == 1


def test_lost_needs_n_lost_invalid_cycles_and_holds_beta_before():
    outs, _ = _run(400, valid=lambda k: not (100 <= k < 102))  # two lost frames: no fault
    assert _first(outs, LOST) is None
    np.testing.assert_array_equal(outs[100].beta, outs[99].beta)  # held, not integrated
    np.testing.assert_array_equal(outs[101].beta, outs[99].beta)
    outs, _ = _run(400, valid=lambda k: not (100 <= k < 110))
    assert _first(outs, LOST) == 100 + DEFAULTS.n_lost - 1
    assert outs[_first(outs, LOST)].fault_cable == 1  # the whole frame: every cable


def test_noisy_sensor_is_caught_by_the_jump_detector():
    rng = np.random.default_rng(3)

    def sensor(k, f, last):
        r = f.copy()
        if k >= 400:
            r[6] += 4.0 * rng.standard_normal()
        return r

    outs, _ = _run(500, sensor)
    k = _first(outs, JUMP)
    assert k is not None and 400 <= k < 450 and outs[k].fault_cable == 7


# --- reactions --------------------------------------------------------------------------------


def _dead(k, f, last, at=300):
    r = f.copy()
    if k >= at:
        r[2] = 0.0
    return r


def test_fallback_ramps_beta_to_zero_and_returns_to_the_inverse_kinematics():
    outs, _ = _run(700, _dead)
    n_ramp = round(DEFAULTS.t_fallback / T)
    beta0 = outs[299].beta
    for j in range(5):
        np.testing.assert_allclose(outs[300 + j].beta, (1.0 - (j + 1) / n_ramp) * beta0, atol=1e-12)
    assert not any(o.fcn_active for o in outs[300:])
    for o in outs[300 + n_ramp :]:  # in IK: l_cmd is the IK's exactly
        np.testing.assert_array_equal(o.l_cmd, KIN.l)
        np.testing.assert_array_equal(o.beta, 0.0)


def test_hold_freezes_beta():
    outs, _ = _run(600, _dead, sup=replace(DEFAULTS, on_fault="hold"))
    assert outs[300].event == 2
    for o in outs[300:]:
        np.testing.assert_array_equal(o.beta, outs[299].beta)
        assert not o.fcn_active


def test_error_raises_naming_cause_and_cable():
    ctrl = FcnController(ROBOT, supervisor=replace(DEFAULTS, on_fault="error"))
    ctrl.step(X, F0)
    bad = F0.copy()
    bad[4] = 120.0
    with pytest.raises(FaultError, match=r"fault range\+jump on cable 5 .*f\[5\] = 120\.0"):
        ctrl.step(X, bad)


def test_recovery_is_bumpless_after_t_recover():
    """The sensor comes back at 0.5 s; FCN resumes t_recover later, blended in; no step of
    Delta l beyond dl_rate_max T on the way, and the forces come back to the limits."""
    outs, forces = _run(3000, lambda k, f, last: _dead(k, f, last) if k < 500 else f.copy())
    ev = [(k, o.event) for k, o in enumerate(outs) if o.event]
    assert [e for _, e in ev] == [1, 3, 4]  # fallback, recover, resumed
    k_recover = ev[1][0]
    assert k_recover == 500 + round(DEFAULTS.t_recover / T) - 1
    step = np.abs(np.diff(_dl(outs), axis=0)).max()
    assert step <= DEFAULTS.dl_rate_max * T + DL_ATOL
    assert outs[-1].fcn_active and outs[-1].fault == 0
    assert outs[-1].p == 1.0
    assert forces[-1].min() >= ROBOT.f_min - 1e-6 and forces[-1].max() <= ROBOT.f_max + 1e-6


# --- limits -----------------------------------------------------------------------------------


def test_limits_hold_and_the_integral_does_not_wind_up():
    tight = replace(DEFAULTS, dl_max=2e-5, dl_rate_max=2e-3)
    outs, _ = _run(1500, sup=tight)
    dl = _dl(outs)
    assert np.abs(dl).max() <= tight.dl_max + DL_ATOL
    assert np.abs(np.diff(dl, axis=0)).max() <= tight.dl_rate_max * T + DL_ATOL
    assert any(o.limited for o in outs)
    # anti-windup: while limited, beta's integral part does not grow: beta stays bounded
    # near the value that saturates the offsets, instead of integrating the whole error
    free, _ = _run(1500)
    assert np.linalg.norm(outs[-1].beta) < np.linalg.norm(free[30].beta) * 10


def test_limits_whatever_the_inputs():
    """Forces that make no sense (random, beyond the limits, no fault detection) cannot push
    Delta l beyond its bounds."""
    rng = np.random.default_rng(5)
    sup = replace(SupervisorParams.inactive(), dl_max=DEFAULTS.dl_max, dl_rate_max=0.01)
    outs, _ = _run(600, lambda k, f, last: 100.0 * rng.random(8), sup=sup)
    dl = _dl(outs)
    assert np.abs(dl).max() <= sup.dl_max + DL_ATOL
    assert np.abs(np.diff(dl, axis=0)).max() <= sup.dl_rate_max * T + DL_ATOL


# --- parameters -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"on_fault": "stop"}, "on_fault must be one of fallback, hold, error"),
        ({"n_frozen": 0}, "n_frozen must be an integer >= 1"),
        ({"dl_max": 0.0}, "dl_max must be > 0"),
        ({"f_plausible_max": -10.0}, "need f_plausible_min < f_plausible_max"),
        ({"t_recover": float("nan")}, "t_recover must be a finite number"),
    ],
)
def test_bad_parameters_name_what_is_wrong(change, message):
    with pytest.raises(ValueError, match=message):
        FcnController(ROBOT, supervisor=replace(DEFAULTS, **change))


def test_defaults_follow_the_robot():
    assert DEFAULTS.f_plausible_max == 4.0 * ROBOT.f_max
    assert DEFAULTS.df_jump == 0.1 * (ROBOT.f_max - ROBOT.f_min)
    assert DEFAULTS.dl_max == pytest.approx(2 * L_HOME.max() * 15.0 / ROBOT.k_c, rel=1e-15)
    assert cause_names(RANGE | JUMP) == "range+jump" and cause_names(0) == "none"
