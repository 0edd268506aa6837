"""The MPC baseline (mpc_fmu) on robots other than the IPAnema Mini: the weights carried over
(MpcWeights.for_robot), tracking on the shipped spatial and planar robots, the planar platform
model (the constrained dynamics of platform.constrained_inverse) against 2-D formulas, and
MpcController.fmu built for a planar 4-cable robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdpr import (
    IPANEMA_MINI_FILE,
    ROBOT_FILES,
    Robot,
    ipanema_mini,
    shipped_robot,
)
from cdpr.pose import rotation_matrix
from mpc_fmu.algorithm import MpcController, MpcWeights, static_reference_forces
from mpc_fmu.platform import linearize, mass_matrix, state_derivative
from mpc_fmu.qp import SOLVED
from mpc_fmu.rigid_sim import followable_acceleration, simulate
from trajectory_fmu.profile import DEFAULT_A_MAX, PointToPoint

EPS = np.finfo(float).eps
MINI = ipanema_mini()


def _motion(robot: Robot, a_max: float) -> PointToPoint:
    """Home -> 30 % of the way to the robot's point r2 at 1 m/s peak and ``a_max``."""
    start = robot.spatial_pose(robot.home)
    goal = robot.spatial_pose(robot.home + 0.3 * (robot.point("r2") - robot.home))
    return PointToPoint(start, goal, 1.0, a_max, t_start=0.005)


# --- the weights ---------------------------------------------------------------------------------


def test_the_minis_weights_are_the_defaults_bit_for_bit():
    """The Mini's tuning is untouched: the carried-over weights of the Mini are the defaults
    exactly (its scale factors are numbers divided by themselves), also for a second Robot
    object read from the same file."""
    assert MpcWeights().for_robot(MINI) == MpcWeights()
    assert MpcWeights().for_robot(Robot.from_file(IPANEMA_MINI_FILE)) == MpcWeights()
    assert MpcController(MINI).weights == MpcWeights()


def test_scaling_makes_a_similar_robot_behave_identically():
    """The Mini with mass, inertia and every force k = 40 times larger is dynamically similar:
    forces k u move it exactly as u moves the Mini. With the carried-over weights (the state
    weights times k^2) the QP is the Mini's with H the same and g and the bounds times k, so
    the closed loop commands k times the Mini's forces and moves identically, up to rounding.

    Tolerance: the two problems' data differ by rounding (relative ~eps, through M^-1 of kM);
    the QP solution's relative error is then at most cond(H_s) eps, H_s the Jacobi-scaled
    Hessian that DAQP solves (measured here on the first cycle), and the stable loop does not
    accumulate it; 100 cond(H_s) eps of the force level, with a factor 100 for the dozens of
    rounded operations per entry."""
    k = 40.0
    similar = MINI.with_(
        mass=MINI.mass * k,
        inertia=MINI.inertia * k,
        f_min=MINI.f_min * k,
        f_max=MINI.f_max * k,
        f_ref=MINI.f_ref * k,
    )
    w0, w = MpcWeights(), MpcWeights().for_robot(similar)
    for name in ("q_pos", "q_rot", "q_vel", "q_angvel", "q_term_vel", "q_term_angvel"):
        # c_t, c_r of the similar robot are the Mini's / k^2, each with a few roundings
        assert getattr(w, name) == pytest.approx(getattr(w0, name) * k**2, rel=16 * EPS)
    assert (w.w_f, w.w_df) == (w0.w_f, w0.w_df)

    traj = PointToPoint(np.zeros(6), np.array([0.06, 0.02, 0.0, 0.0, 0.0, 0.0]), 1.0, t_start=0.005)
    mini = MpcController(MINI)
    captured: list[np.ndarray] = []
    solve = mini.solver.solve

    def capture(H, g, lb, ub):
        if not captured:
            captured.append(H.copy())
        return solve(H, g, lb, ub)

    mini.solver.solve = capture
    a = simulate(mini, traj.pose, 0.1)
    b = simulate(MpcController(similar), traj.pose, 0.1)
    d = 1.0 / np.sqrt(np.diag(captured[0]))
    cond = np.linalg.cond(captured[0] * np.outer(d, d))
    tol = 100.0 * cond * EPS
    assert np.all(a.status == SOLVED) and np.all(b.status == SOLVED)
    assert np.abs(b.f_cmd / k - a.f_cmd).max() <= tol * MINI.f_ref
    assert np.abs(b.x[:, :3] - a.x[:, :3]).max() <= tol * np.abs(a.x[:, :3]).max()


# --- tracking on the shipped robots --------------------------------------------------------------


@pytest.fixture(scope="module")
def mini_error_per_acceleration() -> float:
    """The Mini's peak tracking error per unit acceleration (s^2) on the same kind of motion
    (home -> 30 % of r2, 1 m/s, 27 m/s^2), in the Jacobi loop (one cycle of delay)."""
    traj = _motion(MINI, DEFAULT_A_MAX)
    res = simulate(MpcController(MINI), traj.pose, traj.t_end + 0.05, delay=1)
    assert np.all(res.status == SOLVED)
    return float(res.position_error.max() / DEFAULT_A_MAX)


@pytest.mark.parametrize("name", ["spatial7", "spatial12", "ipanema2_large", "kntu_planar"])
def test_tracks_a_short_motion_with_feasible_forces(name, mini_error_per_acceleration):
    """Home toward r2 at the acceleration the robot's force slack allows (at most the Mini's
    27 m/s^2), in the Jacobi loop: every QP solved, every command within [f_min, f_max] (the
    command is clipped to Eq. 4: no tolerance), the locked coordinates of a planar robot exactly
    0 (the constrained model gives them no acceleration), and the peak error per unit
    acceleration at most twice the Mini's. Why twice: the weights match the Mini's control
    authority on average over each block of DoFs (MpcWeights.for_robot), not along each
    direction; along these motions the authority relative to the block's average differs from
    the Mini's by factors 0.49 to 1.34 on the shipped robots, and the heavier robots' pose
    coupling (the IPAnema 2's centre of mass 0.5 m off its origin) adds to it. The motion ends
    at rest: the error after the stop falls below half its peak."""
    robot = shipped_robot(name)
    goal = _motion(robot, 1.0).x_goal - robot.spatial_pose(robot.home)
    d = np.zeros(6)
    d[:3] = goal[:3] / np.linalg.norm(goal[:3])
    a_max = followable_acceleration(robot, d)
    traj = _motion(robot, a_max)
    res = simulate(MpcController(robot), traj.pose, traj.t_end + 0.05, delay=1)
    assert np.all(res.status == SOLVED)
    assert res.f_cmd.min() >= robot.f_min and res.f_cmd.max() <= robot.f_max
    e = res.position_error
    assert e.max() <= 2.0 * mini_error_per_acceleration * a_max
    assert e[-1] < 0.5 * e.max()
    locked = [i for i in range(6) if i not in robot.dof_index]
    if locked:
        assert np.all(res.x[:, locked] == 0.0)


# --- the planar platform model -------------------------------------------------------------------


def _planar_robot() -> Robot:
    """The KNTU robot standing upright (gravity in its plane, -y) with the centre of mass off
    the origin, so that gravity, the offset and the coupling of the mass matrix all act."""
    r = shipped_robot("kntu_planar")
    return r.with_(gravity=np.array([0.0, -9.81, 0.0]), center_of_mass=np.array([0.03, -0.02, 0.0]))


def test_planar_dynamics_are_the_2d_rigid_body():
    """Eq. 6 restricted to x, y, c (platform.constrained_inverse) against the 2-D rigid body
    written out here: with o the platform origin, c0 = R c the offset of the centre of mass,
    theta'' = alpha and omega the rotation rate,
        m (a_o + alpha x c0 - omega^2 c0) = F,   I_o alpha + m c0 x a_o = tau_o,
    I_o = I_zz + m |c0|^2, F and tau_o the cable and gravity force and moment about o in the
    plane. The locked coordinates' accelerations are exactly 0.

    Tolerance: the two are the same linear 3 x 3 system solved differently; the relative
    difference is bounded by cond(M_2d) eps (M_2d the 2-D mass matrix), with a factor 100 for
    the rounded sums of the wrench."""
    robot = _planar_robot()
    x = np.array([0.05, -0.03, 0.0, 0.0, 0.0, 0.2])
    twist = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 1.5])
    f = np.array([20.0, 35.0, 28.0, 41.0])
    dz = state_derivative(robot, np.concatenate([x, twist]), f, "point")
    assert np.all(dz[[2, 3, 4, 8, 9, 10]] == 0.0)
    R = rotation_matrix(x[3:])
    m, w = robot.mass, twist[5]
    c0 = (R @ robot.center_of_mass)[:2]
    b0 = (R @ robot.b.T).T[:, :2]  # distal anchors in K0, relative to o
    u = robot.a[:, :2] - (x[:2] + b0)
    u /= np.linalg.norm(u, axis=1)[:, None]
    F = (f[:, None] * u).sum(axis=0) + m * robot.gravity[:2]
    tau = np.sum(f * (b0[:, 0] * u[:, 1] - b0[:, 1] * u[:, 0]))
    tau += m * (c0[0] * robot.gravity[1] - c0[1] * robot.gravity[0])
    M2 = np.array(
        [
            [m, 0.0, -m * c0[1]],
            [0.0, m, m * c0[0]],
            [-m * c0[1], m * c0[0], robot.inertia[2, 2] + m * c0 @ c0],
        ]
    )
    rhs = np.array([F[0] + m * w**2 * c0[0], F[1] + m * w**2 * c0[1], tau])
    expected = np.linalg.solve(M2, rhs)
    tol = 100.0 * np.linalg.cond(M2) * EPS
    np.testing.assert_allclose(
        dz[[6, 7, 11]], expected, rtol=tol, atol=tol * np.abs(expected).max()
    )


def test_planar_model_acts_on_the_dof_rows_only():
    """The prediction model of a planar robot: Bc = [0; M^-1 A^T] has exactly zero rows for the
    locked coordinates and, on the DoF rows, (S^T M S)^-1 times the DoF rows of A^T
    (robot.dof_rows); the static distribution balances the DoF rows of A^T f + g.

    Tolerances: cond(S^T M S) eps for the 3 x 3 solve (x 100 for the rounded products), and for
    the balance cond(A_dof^T) eps relative to |A_dof^T| |f| (the pseudo-inverse's residual)."""
    robot = _planar_robot()
    x = np.array([0.05, -0.03, 0.0, 0.0, 0.0, 0.2])
    u0 = static_reference_forces(robot, x, robot.f_ref, "point")
    lm = linearize(robot, x, np.zeros(6), u0, "point")
    assert np.all(lm.Bc[[2, 3, 4, 8, 9, 10]] == 0.0)
    idx = list(robot.dof_index)
    Mdd = mass_matrix(robot, rotation_matrix(x[3:]))[np.ix_(idx, idx)]
    AT = robot.dof_rows(lm.kin.AT)
    expected = np.linalg.solve(Mdd, AT)
    tol = 100.0 * np.linalg.cond(Mdd) * EPS
    np.testing.assert_allclose(
        lm.Bc[6:][idx], expected, rtol=tol, atol=tol * np.abs(expected).max()
    )
    g = robot.dof_rows(robot.gravity_wrench(rotation_matrix(x[3:])))
    residual = np.abs(AT @ u0 + g).max()
    assert residual <= 100.0 * np.linalg.cond(AT) * EPS * np.abs(AT).max() * np.abs(u0).sum()


def test_a_spatial_pose_with_locked_coordinates_is_ignored_by_a_planar_mpc():
    """The model cannot move a planar robot's z, a, b: the command does not depend on them in
    the measured pose (the plane holds them; the FMU refuses them in x_des)."""
    robot = shipped_robot("kntu_planar")
    x_des = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    f = np.full(robot.m, robot.f_ref)
    clean = MpcController(robot).step(x_des, np.zeros(6), np.zeros(6), f)
    tilted = MpcController(robot).step(
        x_des, np.array([0.0, 0.0, 0.01, 0.02, -0.02, 0.0]), np.zeros(6), f
    )
    assert clean.status == SOLVED
    np.testing.assert_array_equal(clean.f_cmd, tilted.f_cmd)


# --- MpcController.fmu for a planar 4-cable robot ------------------------------------------------


@pytest.fixture(scope="module")
def planar_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sims.cosim.build import FmuSpec, build_fmu, validate

    spec = FmuSpec("mpc_fmu/mpc_controller_fmu.py", ("fmu_common", "cdpr", "mpc_fmu"))
    path = build_fmu(
        spec, tmp_path_factory.mktemp("mpc_planar"), robot_file=ROBOT_FILES["kntu_planar"]
    )
    assert validate(path) == []
    return path


def test_planar_fmu_is_sized_and_started_from_its_robot(planar_fmu: Path):
    from fmpy import read_model_description

    robot = shipped_robot("kntu_planar")
    md = read_model_description(str(planar_fmu))
    v = {x.name: x for x in md.modelVariables}
    assert f"f[{robot.m}]" in v and f"f[{robot.m + 1}]" not in v
    assert f"f_cmd[{robot.m}]" in v and f"f_cmd[{robot.m + 1}]" not in v
    assert "x_des[6]" in v  # the pose stays spatial
    for name in ("f_min", "f_max", "f_ref"):
        assert float(v[name].start) == getattr(robot, name)
    w = MpcWeights().for_robot(robot)
    # the modelDescription writes 16 significant digits: the start value is the weight to
    # within half a unit in the 16th digit (relative 5e-16 up to the decimal's own rounding)
    for name in ("q_pos", "q_rot", "q_vel", "q_angvel", "q_term_vel", "q_term_angvel"):
        assert float(v[name].start) == pytest.approx(getattr(w, name), rel=1e-15)
    assert f"built for robot {robot.name}" in md.description and "n = 3" in md.description


def test_planar_fmu_runs_alone(planar_fmu: Path):
    from fmpy import simulate_fmu

    robot = shipped_robot("kntu_planar")
    names = [f"f_cmd[{i}]" for i in range(1, robot.m + 1)]
    res = simulate_fmu(
        str(planar_fmu),
        stop_time=0.01,
        step_size=1e-3,
        output_interval=1e-3,
        start_values={"x_des[1]": 0.002},
        output=[*names, "qp_status"],
    )
    assert np.all(res["qp_status"] == 0)
    F = np.array([res[n] for n in names])
    assert F.min() >= robot.f_min and F.max() <= robot.f_max
    # x_des 2 mm ahead in +x: cables 3 and 4 (anchors at +x) pull harder than f_ref
    assert F[2, -1] > robot.f_ref and F[3, -1] > robot.f_ref


# fmpy's logger proxy (fmpy.logging.addLoggerProxy) keeps the last logger it was given in a C
# global, which the next FMU that logs without a logger of its own calls: the callbacks of these
# instances must outlive them, or a later test's log message jumps into a freed ctypes thunk (a
# segfault seen with the conftest's function-scoped open_fmu). Kept for the process here.
_CALLBACKS: list[object] = []


class _Opened:
    """An instantiated FMU, its variables by name and the messages it logged with status error
    or worse."""

    def __init__(self, path: Path, where: Path, name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        from sims.cosim.master import fmi2_callbacks

        md = read_model_description(str(path))
        unzip = extract(str(path), unzipdir=str(where / f"{path.stem}_{name}"))
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzip,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        callbacks = fmi2_callbacks(
            lambda _n, status, _c, text: self.messages.append((status, text))
        )
        _CALLBACKS.append(callbacks)
        self.fmu.instantiate(callbacks=callbacks, loggingOn=True)

    def errors(self) -> list[str]:
        return [text for status, text in self.messages if status >= 3]


@pytest.fixture
def open_planar(planar_fmu: Path, tmp_path: Path):
    opened: list[_Opened] = []

    def factory(name: str) -> _Opened:
        opened.append(_Opened(planar_fmu, tmp_path, name))
        return opened[-1]

    yield factory
    for h in reversed(opened):
        h.fmu.freeInstance()


def test_planar_fmu_refuses_a_robot_file_of_another_m_and_n(open_planar):
    """A robot_file with another m and n than the build's robot: fmi2Error at
    fmi2ExitInitializationMode, the reason one line naming both robots."""
    from fmpy.fmi1 import FMICallException

    h = open_planar("other_robot")
    h.fmu.setString([h.vr["robot_file"]], [str(IPANEMA_MINI_FILE)])
    h.fmu.setupExperiment(startTime=0.0)
    h.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        h.fmu.exitInitializationMode()
    reason = [m for m in h.errors() if "RobotFileError" in m][0].splitlines()[0]
    assert "'IPAnema Mini' (m = 8 cables, n = 6, spatial)" in reason
    assert "built for robot 'KNTU planar (CASPR)' (m = 4, n = 3, planar)" in reason


def test_planar_fmu_refuses_a_locked_coordinate_in_x_des(open_planar):
    """A desired z other than 0 on the planar robot: fmi2Error at the step, naming the
    element."""
    from fmpy.fmi1 import FMICallException

    h = open_planar("locked")
    h.fmu.setupExperiment(startTime=0.0)
    h.fmu.enterInitializationMode()
    h.fmu.exitInitializationMode()
    h.fmu.setReal([h.vr["x_des[3]"]], [0.01])
    with pytest.raises(FMICallException):
        h.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert any("x_des[3] (z) = 0.01" in m and "locked at 0" in m for m in h.errors())
