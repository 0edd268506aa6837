"""The plant's loop elements (command delay, drive feed-forward, cable stiffness ratio, force
measurement chain) and the loop they make with the FCN controller: the plant seen by the PID
at r0 against the paper's Section 4.1 loop, and the default closed loop on the Trajectory FMU's
default motion. Model objects only (no FMI); the FMU-level closed loop is in
test_default_loop_fmu.py."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from cdpr import ipanema_mini
from cdpr.kinematics import inverse_kinematics
from fcn_fmu.algorithm import PAPER_GAINS, FcnController
from fcn_fmu.slave import T_F_DEFAULT
from plant_fmu.errors import PlantParameterError
from plant_fmu.model import CdprPlant
from plant_fmu.params import DriveParams, SensorParams
from plant_fmu.presets import LOOP_PRESETS
from trajectory_fmu.profile import DEFAULT_A_MAX, PointToPoint
from trajectory_fmu.slave import default_motion

DT = 1e-3
IDEAL_SENSOR = SensorParams(average_cycles=0, lowpass_hz=0.0, delay_cycles=0)


@pytest.fixture(scope="module")
def robot():
    return ipanema_mini()


def _ramp(robot, p: CdprPlant, n: int, speed: float = 0.2) -> list[np.ndarray]:
    """Command the nominal IK of a motion along x at ``speed`` m/s for n steps; the commands."""
    cmds = []
    for k in range(n):
        x = np.array([speed * DT * (k + 1), 0.0, 0.0, 0.0, 0.0, 0.0])
        cmds.append(inverse_kinematics(robot, x).l)
    return cmds


# --------------------------------------------------------------------------- the elements


def test_presets_and_robot_file_fields(robot):
    assert CdprPlant(robot).drive == DriveParams() and CdprPlant(robot).sensor == SensorParams()
    assert LOOP_PRESETS["paper"] == (DriveParams(), SensorParams())
    ideal = CdprPlant(robot, loop="ideal")
    assert (ideal.drive, ideal.sensor) == LOOP_PRESETS["ideal"]
    assert ideal.drive.stiffness_ratio == 1.0 and ideal.drive.delay_cycles == 0
    with pytest.raises(PlantParameterError, match="unknown loop-dynamics preset 'fast'"):
        CdprPlant(robot, loop="fast")
    rob = robot.with_(
        extras={"drive": {"delay_cycles": 3}, "sensor": {"lowpass_hz": 20.0, "delay_cycles": 2}}
    )
    p = CdprPlant(rob)
    assert p.drive.delay_cycles == 3 and p.sensor.lowpass_hz == 20.0
    assert p.sensor.delay_cycles == 2 and p.sensor.average_cycles == SensorParams().average_cycles


@pytest.mark.parametrize(
    ("drive", "sensor", "name"),
    [
        ({"delay_cycles": -1}, {}, "drive.delay_cycles"),
        ({"delay_cycles": 1.5}, {}, "drive.delay_cycles"),
        ({"velocity_ff": 1.2}, {}, "drive.velocity_ff"),
        ({"stiffness_ratio": 0.0}, {}, "drive.stiffness_ratio"),
        ({}, {"average_cycles": 5000}, "sensor.average_cycles"),
        ({}, {"lowpass_hz": -1.0}, "sensor.lowpass_hz"),
        ({}, {"lowpass_zeta": -0.5}, "sensor.lowpass_zeta"),
        ({}, {"delay_cycles": True}, "sensor.delay_cycles"),
    ],
)
def test_bad_loop_parameters_name_the_parameter(robot, drive, sensor, name):
    with pytest.raises(PlantParameterError, match=f"parameter '{name}'"):
        CdprPlant(robot, drive=DriveParams(**drive), sensor=SensorParams(**sensor))


def test_measurement_chain_equals_its_definition(robot):
    """The measured forces are SensorParams' chain applied to the true forces, rebuilt here
    from its documented stages with scipy: 20-sample moving average, the second-order low-pass
    discretized with a first-order hold (scipy's "foh"), the first-order filter_tau stage, and
    a whole-step delay; the chain starts at rest at the initial forces."""
    sensor = SensorParams(lowpass_hz=14.0, lowpass_zeta=0.707, filter_tau=0.003, delay_cycles=2)
    p = CdprPlant(robot, sensor=sensor)
    f0 = p.f_true
    true, meas = [], []
    for lc in _ramp(robot, p, 150, speed=0.3):
        p.l_cmd = lc
        p.step(DT)
        true.append(p.f_true)
        meas.append(p.f)
    true, meas = np.array(true), np.array(meas)
    assert np.ptp(true[:, 0]) > 1.0  # the forces really change
    u = np.vstack([np.tile(f0, (sensor.average_cycles, 1)), true])  # at rest before
    a = np.array([u[k : k + 20].mean(axis=0) for k in range(1, len(u) - 19)])
    w = 2.0 * math.pi * sensor.lowpass_hz
    num, den, _ = signal.cont2discrete(
        ([w * w], [1.0, 2.0 * sensor.lowpass_zeta * w, w * w]), DT, method="foh"
    )
    num, den = np.ravel(num), np.ravel(den)
    zi = signal.lfilter_zi(num, den)
    b = np.column_stack(
        [signal.lfilter(num, den, a[:, i], zi=zi * f0[i])[0] for i in range(robot.m)]
    )
    alpha = 1.0 - math.exp(-DT / sensor.filter_tau)
    c = signal.lfilter([alpha], [1.0, alpha - 1.0], b, axis=0, zi=np.array([f0 * (1 - alpha)]))[0]
    expected = np.vstack([np.tile(f0, (2, 1)), c[:-2]])
    np.testing.assert_allclose(meas, expected, rtol=0, atol=1e-9)
    assert np.max(np.abs(meas - true)) > 0.5  # and the chain really delays and smooths


def test_command_delay_shifts_the_response_by_whole_steps(robot):
    """With delay_cycles = 2 the plant does after step k + 2 exactly what it does after step k
    without the delay (the plant is time-invariant and starts at rest)."""
    a = CdprPlant(robot, drive=DriveParams(delay_cycles=0), sensor=IDEAL_SENSOR)
    b = CdprPlant(robot, drive=DriveParams(delay_cycles=2), sensor=IDEAL_SENSOR)
    fa, fb = [], []
    for lc in _ramp(robot, a, 60) + [None] * 2:
        if lc is not None:
            a.l_cmd = lc
            b.l_cmd = lc
        a.step(DT)
        b.step(DT)
        fa.append(a.f_true)
        fb.append(b.f_true)
    fa, fb = np.array(fa), np.array(fb)
    np.testing.assert_allclose(fb[2:], fa[:-2], rtol=0, atol=1e-10)
    assert np.max(np.abs(fb[:2] - fb[0])) < 1e-9  # nothing moves before the command arrives
    assert np.max(np.abs(fa[1] - fa[0])) > 1e-3


def test_velocity_feed_forward_removes_the_following_error(robot):
    """Without feed-forward a ramp leaves the P position loop a following error of about
    v / kp of unstrained length per cable; with full feed-forward it is almost gone."""
    errs = {}
    for ff in (0.0, 1.0):
        p = CdprPlant(robot, drive=DriveParams(velocity_ff=ff, delay_cycles=0), sensor=IDEAL_SENSOR)
        cmds = _ramp(robot, p, 120)
        for lc in cmds:
            p.l_cmd = lc
            p.step(DT)
        target = cmds[-1] + p.calib.delta  # the drive's setpoint at the end (no zero errors)
        errs[ff] = target - p.theta * robot.winch_radius
    speed = (cmds[-1] - cmds[-2]) / DT  # cable speeds, m/s
    moving = np.abs(speed) > 0.02
    np.testing.assert_allclose(errs[0.0][moving], speed[moving] / 300.0, rtol=0.1)
    assert np.max(np.abs(errs[1.0][moving])) < 0.05 * np.min(np.abs(errs[0.0][moving]))


def test_stiffness_ratio_scales_the_force_response_not_the_calibration(robot):
    """The calibration knows the cables' stiffness: the pretension at the calibration pose is
    the same; a length change makes stiffness_ratio times the force change."""
    plants = {r: CdprPlant(robot, drive=DriveParams(stiffness_ratio=r)) for r in (1.0, 1.37)}
    np.testing.assert_allclose(plants[1.37].f_true, plants[1.0].f_true, rtol=0, atol=1e-8)
    df = {}
    for r, p in plants.items():
        f0 = p.f_true
        p.l_cmd = p.l_cmd - np.array([1e-5, 0, 1e-5, 0, 1e-5, 0, 1e-5, 0])
        for _ in range(600):
            p.step(DT)
        df[r] = p.f_true - f0
    assert np.min(np.abs(df[1.0])) > 0.02
    np.testing.assert_allclose(df[1.37] / df[1.0], 1.37, rtol=0.03)


def test_state_round_trip_with_the_loop_elements(robot):
    """get_state/set_state carry the command queue and the whole measurement chain (and the
    noise generator): a restored step is bit for bit the same, also in a fresh model."""
    kw = {
        "drive": DriveParams(delay_cycles=3),
        "sensor": SensorParams(noise_std=0.1, filter_tau=0.002, delay_cycles=2),
        "errors": "table2",
    }
    p = CdprPlant(robot, **kw)
    lay = p.state_layout()
    assert lay["cmd_queue"].stop - lay["cmd_queue"].start == 3 * 2 * robot.m + 1
    n_chain = (20 + 2 + 1 + 1 + 2) * robot.m + 2  # average, low-pass x and u, tau, delay, index
    assert lay["sensor_chain"].stop - lay["sensor_chain"].start == n_chain
    cmds = _ramp(robot, p, 40)
    for lc in cmds[:25]:
        p.l_cmd = lc
        p.step(DT)
    s = p.get_state()

    def run(q: CdprPlant) -> np.ndarray:
        rows = []
        for lc in cmds[25:]:
            q.l_cmd = lc
            q.step(DT)
            rows.append(np.r_[q.get_state(), q.f])
        return np.array(rows)

    first = run(p)
    p.set_state(s)
    np.testing.assert_array_equal(run(p), first)
    q = CdprPlant(robot, **kw)
    q.set_state(s)
    np.testing.assert_array_equal(run(q), first)


# ------------------------------------------------------------------- the loop with the FCN


def jacobi_loop(
    plant: CdprPlant,
    ctrl: FcnController,
    n: int,
    x_des: Callable[[float], np.ndarray] = lambda t: np.zeros(6),
    f_ref: Callable[[float], float] = lambda t: 17.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The co-simulation's Jacobi order at 1 ms: the controller computes from the forces
    measured at t_k (the end of the previous cycle), the plant applies that command during the
    next step. Returns (f_ref, measured forces, true forces) at t_0 .. t_n."""
    l_out = inverse_kinematics(ctrl.robot, x_des(0.0), ctrl.kinematics).l
    fr, fm, ft = np.empty(n + 1), np.empty((n + 1, plant.m)), np.empty((n + 1, plant.m))
    for k in range(n + 1):
        t = k * DT
        fr[k], fm[k], ft[k] = f_ref(t), plant.f, plant.f_true
        if k == n:
            break
        plant.l_cmd = l_out
        l_out = ctrl.step(x_des(t), fm[k], fr[k]).l_cmd
        plant.step(DT)
    return fr, fm, ft


def measure_g(robot, w: float, K_p: float = 0.5) -> complex:
    """G(jw) of Eq. 16 at r0: the loop closed by R = K_p (P only, as Section 3.4's
    experiment), f_ref = 17.5 + 0.5 sin(w t); M(jw) = F_bar / F_ref from a least-squares fit
    over 4 whole periods after 3 settling periods, G = M / (K_p (1 - M))."""
    plant = CdprPlant(robot)
    ctrl = FcnController(robot, K_p=K_p, K_i=0.0, K_d=0.0)
    t0, period = 0.2, 2.0 * math.pi / w
    n = int(math.ceil((t0 + 7 * period) / DT)) + 1
    fr, fm, _ = jacobi_loop(
        plant, ctrl, n, f_ref=lambda t: 17.5 + (0.5 * math.sin(w * (t - t0)) if t >= t0 else 0.0)
    )
    t = np.arange(n + 1) * DT
    sel = (t >= t0 + 3 * period) & (t < t0 + 7 * period)
    X = np.column_stack([np.sin(w * (t[sel] - t0)), np.cos(w * (t[sel] - t0)), np.ones(sel.sum())])
    cu = np.linalg.lstsq(X, fr[sel], rcond=None)[0]
    cy = np.linalg.lstsq(X, fm[sel].mean(axis=1), rcond=None)[0]
    M = complex(cy[0], cy[1]) / complex(cu[0], cu[1])
    return M / (K_p * (1.0 - M))


def _paper_r(w: float) -> complex:
    """Eq. 15 with the paper's gains at jw."""
    return PAPER_GAINS["K_p"] + 1j * (PAPER_GAINS["K_d"] * w - PAPER_GAINS["K_i"] / w)


def test_identified_plant_is_the_papers_loop(robot):
    """G(j17.6) and G(j194) measured on the default plant give the paper's design (Section 4.1)
    within the issue's ranges.

    The paper's loop back-solved from its gains and margins: G(j17.6) = 1.37 at -26.4 deg (PM
    80 deg at w_gc 17.6 rad/s) and G(j194) = 0.149 at -259.8 deg (GM 15.2 dB at w_pc 194 rad/s).
    From the measured G(j17.6), Eqs. 17/18 with phi_m = 80 deg and K_i = 14.3 give K_p and K_d,
    which must be within 25 % and 40 % of 0.206 and 0.0063. At 194 rad/s the paper's R must
    leave 15.2 +- 2.5 dB of gain with the phase within 20 deg of -180 deg (the loop's phase
    falls ~0.9 deg per rad/s there, so the phase crossover is within ~25 rad/s of 194).
    """
    g_gc, g_pc = measure_g(robot, 17.6), measure_g(robot, 194.0)
    print(
        f"G(j17.6) = {abs(g_gc):.3f} at {math.degrees(np.angle(g_gc)):.1f} deg; G(j194) = "
        f"{abs(g_pc):.4f} at {math.degrees(np.angle(g_pc)) % 360 - 360:.1f} deg"
    )
    R_gc = -np.exp(1j * math.radians(80.0)) / g_gc
    K_p = R_gc.real  # Eq. 17
    K_d = (R_gc.imag + 14.3 / 17.6) / 17.6  # Eq. 18
    assert abs(K_p / 0.206 - 1.0) < 0.25, K_p
    assert abs(K_d / 0.0063 - 1.0) < 0.40, K_d
    H = _paper_r(194.0) * g_pc
    gm_db = -20.0 * math.log10(abs(H))
    phase = math.degrees(np.angle(H)) % 360.0 - 360.0
    assert abs(gm_db - 15.2) < 2.5, gm_db
    assert abs(phase + 180.0) < 20.0, phase


def test_default_closed_loop_on_the_default_motion(robot):
    """The FMUs' defaults as model objects: the paper's gains with T_f, the default plant, the
    Trajectory FMU's default motion (r0 -> r3 at 1 m/s, which ends outside the wrench-feasible
    workspace, so p > 1 there), Jacobi at 1 ms: no cable below 1 N or above f_max + 5 N, and
    the loop settles at r3 instead of oscillating."""
    # the Mini's r0 -> r3 at 1 m/s, 27 m/s^2 (its robot file's [trajectory])
    x_start, x_goal, v_max, a_max = default_motion()
    assert np.array_equal(x_goal, robot.spatial_pose(robot.point("r3")))
    assert (v_max, a_max) == (1.0, DEFAULT_A_MAX)
    profile = PointToPoint(np.array(x_start), np.array(x_goal), v_max, a_max, 0.0)
    ctrl = FcnController(robot, **PAPER_GAINS, T_f=T_F_DEFAULT)
    _, fm, ft = jacobi_loop(CdprPlant(robot), ctrl, 1000, x_des=profile.pose)
    print(
        f"measured forces {fm.min():.2f} .. {fm.max():.2f} N, true {ft.min():.2f} .. "
        f"{ft.max():.2f} N"
    )
    for f in (fm, ft):
        assert f.min() >= 1.0 and f.max() <= robot.f_max + 5.0
    assert np.max(np.ptp(fm[-200:], axis=0)) < 0.05  # settled: the last 0.2 s
    assert fm[-1].min() < robot.f_min or fm[-1].max() > robot.f_max  # r3: outside, p > 1


def test_ideal_loop_is_kept_for_comparison(robot):
    """The "ideal" preset is the near-ideal loop: unit static gain (Eq. 19's stiffness) and
    almost no phase at 17.6 rad/s, where the default has the paper's 1.37 at about -26 deg."""
    plant = CdprPlant(robot, loop="ideal")
    ctrl = FcnController(robot, K_p=0.1, K_i=0.0, K_d=0.0)
    w, t0 = 17.6, 0.2
    period = 2.0 * math.pi / w
    n = int(math.ceil((t0 + 7 * period) / DT)) + 1
    fr, fm, _ = jacobi_loop(
        plant, ctrl, n, f_ref=lambda t: 17.5 + (0.5 * math.sin(w * (t - t0)) if t >= t0 else 0.0)
    )
    t = np.arange(n + 1) * DT
    sel = t >= t0 + 3 * period
    X = np.column_stack([np.sin(w * (t[sel] - t0)), np.cos(w * (t[sel] - t0)), np.ones(sel.sum())])
    cu = np.linalg.lstsq(X, fr[sel], rcond=None)[0]
    cy = np.linalg.lstsq(X, fm[sel].mean(axis=1), rcond=None)[0]
    M = complex(cy[0], cy[1]) / complex(cu[0], cu[1])
    G = M / (0.1 * (1.0 - M))
    assert abs(abs(G) - 1.0) < 0.05 and abs(math.degrees(np.angle(G))) < 5.0
    assert replace(DriveParams(), delay_cycles=0, stiffness_ratio=1.0) == plant.drive
