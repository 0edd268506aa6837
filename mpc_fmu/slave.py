"""The slave of ``MpcController.fmu``: thin FMI glue over
:class:`mpc_fmu.algorithm.MpcController` (the MPC baseline of Section 4.2).

Inputs ``x_des[1..6]`` (desired pose: m, rad), ``x[1..6]`` and ``xd[1..6]`` (the platform's
measured pose and twist [v; omega], omega in K0: m/s, rad/s), ``f[1..m]`` (measured forces, N).
Outputs ``f_cmd[1..m]`` (commanded cable forces for the plant in force actuation mode, N),
``p`` (Eq. 12 of the *measured* forces f, as the FCN controller reports it, so that Figure 6
compares like with like; the command itself always satisfies Eq. 4), ``f_mean`` (Eq. 20 of the
measured forces, N), ``qp_iterations`` and ``qp_status`` (Integer):

    0 solved; 1 QP infeasible (f_min > f_max); 2 iteration limit; 3 solver failure;
    4 prediction model undefined at the measured state; 5 non-finite or out-of-bounds solution.

On any non-zero status the command is the last feasible one, and the FMU logs a warning (with
the status and the reason) through the FMI logger; the step itself succeeds, so the master
carries on and sees the status output.

Parameters: ``horizon`` (prediction steps N), ``blocks`` (move-blocking blocks Nc), ``q_pos``,
``q_rot``, ``q_vel``, ``q_angvel``, ``w_f``, ``w_df`` (cost weights), ``f_min``, ``f_max``,
``f_ref`` (N; f_min, f_max and f_ref are tunable between steps), ``p_scale`` (Eq. 12),
``kinematics``, ``solver`` (daqp or osqp), ``robot_file`` (empty: the robot of the build),
``sample_time`` (s, default 1 ms). Defaults and their reasons: mpc_fmu/algorithm.py and
docs/mpc.md.

The robot of the build (:func:`fmu_common.built_robot`: the ``resources/robot.toml`` that
``cdpr-fcn build --robot FILE`` bundles; the shipped IPAnema Mini by default) sizes the
interface (``f[1..m]``, ``f_cmd[1..m]``) and gives the start values: f_min, f_max, f_ref, the
weights of :meth:`mpc_fmu.algorithm.MpcWeights.for_robot` (the Mini's tuning carried over to
the robot's mass, inertia and geometry), the home pose as ``x_des`` and ``x``; its geometry and
mass are the file's. A ``robot_file`` whose robot has another m or n than the build's is
refused at initialization (fmi2Error, one line naming both robots). The pose ports stay
spatial, [x, y, z, a, b, c], for every robot: a planar robot (n = 3) moves in x, y and c, its
z, a and b are locked at 0; a desired pose with one of them other than 0 is refused (fmi2Error
naming the element), the measured pose's and twist's are not used (the plane holds them).

Initialization Mode (outputs read before ``fmi2ExitInitializationMode``, see
:class:`fmu_common.FmuSlave`): ``f_cmd`` is the measured ``f`` clipped to [f_min, f_max], ``p``
and ``f_mean`` those of ``f`` (Eqs. 12, 20), ``qp_iterations`` and ``qp_status`` 0: the values
the outputs have after initialization, before the first cycle.

Timing: ``fmi2DoStep(t, h)`` with h = n sample times runs n cycles on the inputs set at t (the
reference is extrapolated over them from the desired velocity and acceleration, which are
estimated from the x_des samples of successive communication points); any other h is refused.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from cdpr import Robot, RobotFileError, check_model, load_robot
from cdpr.forces import P_SCALE_PAPER, violation_p
from fmu_common import FmuSlave, built_robot
from mpc_fmu.algorithm import DEFAULTS, MpcWeights, ReferenceEstimator
from mpc_fmu.algorithm import MpcController as MpcAlgorithm
from mpc_fmu.qp import SOLVED

POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
TWIST_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
POSE_NAMES = ("x", "y", "z", "a", "b", "c")


def robot_for(robot_file: str, built: Robot) -> Robot:
    """The robot of the ``robot_file`` parameter: the robot of the build if empty, else the
    file's robot, which must have the build's m (the interface's size) and n and motion (the
    pose's locked coordinates).

    Raises
    ------
    cdpr.RobotFileError
        One line naming the file's robot and the build's, with both m and n.
    """
    if not robot_file:
        return built
    robot = load_robot(robot_file)
    if robot.m != built.m or robot.dof_index != built.dof_index:
        raise RobotFileError(
            f"robot_file {robot_file!r} is robot {robot.name!r} (m = {robot.m} cables, n = "
            f"{robot.n}, {robot.motion}); this MpcController.fmu is built for robot "
            f"{built.name!r} (m = {built.m}, n = {built.n}, {built.motion})"
        )
    return robot


class MpcController(FmuSlave):
    """Model predictive force controller (Santos et al.; Section 4.2 of the paper)."""

    description = "MPC baseline for a CDPR: QP over cable forces with hard force limits"
    # hosts such as fmpy.simulate_fmu take their communication step from here
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.001)
    initial_dependencies = {
        "f_cmd": ("f", "f_min", "f_max"),
        "p": ("f", "f_min", "f_max", "p_scale"),
        "f_mean": ("f",),
        "qp_iterations": (),
        "qp_status": (),
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        robot = self._built = built_robot()
        m, home = robot.m, robot.spatial_pose(robot.home)
        w = MpcWeights().for_robot(robot)
        self.add_parameter("horizon", DEFAULTS["horizon"], description="prediction steps N")
        self.add_parameter("blocks", DEFAULTS["blocks"], description="move-blocking blocks Nc")
        self.add_parameter("q_pos", w.q_pos, unit="1/m2", description="position error weight")
        self.add_parameter("q_rot", w.q_rot, unit="1/rad2", description="angle error weight")
        self.add_parameter("q_vel", w.q_vel, unit="s2/m2", description="velocity error weight")
        self.add_parameter(
            "q_angvel", w.q_angvel, unit="s2/rad2", description="angular velocity error weight"
        )
        self.add_parameter("w_f", w.w_f, unit="1/N2", description="|f - f_ref| weight (Eq. 9)")
        self.add_parameter("w_df", w.w_df, unit="1/N2", description="force variation weight")
        self.add_parameter(
            "q_term_vel", w.q_term_vel, unit="s2/m2", description="terminal velocity weight"
        )
        self.add_parameter(
            "q_term_angvel",
            w.q_term_angvel,
            unit="s2/rad2",
            description="terminal angular velocity weight",
        )
        self.add_parameter(
            "input_delay",
            DEFAULTS["input_delay"],
            description="cycles before a command acts (1: Jacobi co-simulation loop)",
        )
        self.add_parameter(
            "f_min", robot.f_min, unit="N", description="lower force limit (Eq. 4)", tunable=True
        )
        self.add_parameter(
            "f_max", robot.f_max, unit="N", description="upper force limit (Eq. 4)", tunable=True
        )
        self.add_parameter(
            "f_ref", robot.f_ref, unit="N", description="desired force level (Eq. 9)", tunable=True
        )
        self.add_parameter("p_scale", P_SCALE_PAPER, unit="1/N", description="slope of p (Eq. 12)")
        self.add_parameter("kinematics", "pulley", description="kinematic model: point or pulley")
        self.add_parameter("solver", DEFAULTS["solver"], description="QP solver: daqp or osqp")
        self.add_parameter(
            "robot_file", "", description="robot TOML file; empty: the robot of the build"
        )
        # the instance attribute shadows FmuSlave.sample_time, so check_sample_time uses it
        self.add_parameter(
            "sample_time", DEFAULTS["sample_time"], unit="s", description="controller cycle time"
        )
        self.add_vector_input("x_des", home, unit=POSE_UNITS, description="desired pose")
        self.add_vector_input("x", home, unit=POSE_UNITS, description="measured pose")
        self.add_vector_input(
            "xd", np.zeros(6), unit=TWIST_UNITS, description="measured twist [v; omega in K0]"
        )
        self.add_vector_input(
            "f", np.full(m, robot.f_ref), unit="N", description="measured cable forces"
        )
        self.add_vector_output(
            "f_cmd", np.full(m, robot.f_ref), unit="N", description="commanded cable forces"
        )
        self.add_output("p", 1.0, description="force limit violation of the measured f (Eq. 12)")
        self.add_output("f_mean", robot.f_ref, unit="N", description="mean measured force (Eq. 20)")
        self.add_output("qp_iterations", 0, description="QP solver iterations of the last cycle")
        self.add_output(
            "qp_status",
            0,
            description="0 solved, 1 infeasible, 2 iteration limit, 3 solver failure, "
            "4 model undefined, 5 invalid solution (non-zero: last feasible command held)",
        )
        self.algorithm: MpcAlgorithm | None = None
        self.reference = ReferenceEstimator()
        self.failures = 0

    def initialize(self, start_time: float) -> None:
        """Build the controller from the final parameters; f_cmd starts at the clipped f."""
        check_model(self.kinematics, "parameter kinematics")
        robot = robot_for(self.robot_file, self._built)
        self.algorithm = MpcAlgorithm(
            robot,
            horizon=self.horizon,
            blocks=self.blocks,
            sample_time=self.sample_time,
            weights=MpcWeights(
                self.q_pos,
                self.q_rot,
                self.q_vel,
                self.q_angvel,
                self.w_f,
                self.w_df,
                self.q_term_vel,
                self.q_term_angvel,
            ),
            f_ref=self.f_ref,
            f_min=self.f_min,
            f_max=self.f_max,
            p_scale=self.p_scale,
            kinematics=self.kinematics,
            solver=self.solver,
            input_delay=self.input_delay,
        )
        self.reference.reset()
        self.initial_outputs()

    def initial_outputs(self) -> None:
        """The outputs before the first cycle: f clipped to the limits, p and f_mean of f."""
        self.f_cmd[:] = np.clip(self.f, self.f_min, self.f_max)
        self.p = float(violation_p(self.f, self.f_min, self.f_max, self.p_scale))
        self.f_mean = float(np.mean(self.f))
        self.qp_iterations = 0
        self.qp_status = 0

    def step(self, current_time: float, step_size: float) -> None:
        """Run the controller cycles that fit in the communication step."""
        a = self.algorithm
        if a is None:
            raise RuntimeError("fmi2DoStep before fmi2ExitInitializationMode")
        cycles = self.check_sample_time(step_size)
        self._check_locked(a.robot)
        # tunable limits and force level: the algorithm reads them every cycle
        a.f_min, a.f_max, a.f_ref = float(self.f_min), float(self.f_max), float(self.f_ref)
        xd_des, xdd_des = self.reference.update(self.x_des, step_size)
        for j in range(cycles):
            x_ref = self.x_des + (j * a.T) * xd_des + (0.5 * (j * a.T) ** 2) * xdd_des
            out = a.step(x_ref, self.x, self.xd, self.f, xd_des + (j * a.T) * xdd_des, xdd_des)
            if out.status != SOLVED:
                self.failures += 1
                self.log(
                    f"[{self.instance_name}] t={current_time + j * a.T:.6g} s: qp_status "
                    f"{out.status}: {out.message}",
                    Fmi2Status.warning,
                )
        self.f_cmd[:] = out.f_cmd
        self.p = out.p
        self.f_mean = out.f_mean
        self.qp_iterations = int(out.iterations)
        self.qp_status = int(out.status)

    def _check_locked(self, robot: Robot) -> None:
        """Refuse a desired pose whose locked coordinate (a planar robot's z, a, b) is not 0."""
        for i in range(6):
            if i not in robot.dof_index and self.x_des[i] != 0.0:
                raise ValueError(
                    f"input x_des[{i + 1}] ({POSE_NAMES[i]}) = {float(self.x_des[i])!r}: robot "
                    f"{robot.name!r} is {robot.motion} (moves in "
                    f"{', '.join(POSE_NAMES[j] for j in robot.dof_index)}); {POSE_NAMES[i]} is "
                    "locked at 0"
                )

    def get_internal_state(self) -> Any:
        """The last feasible command and the x_des history (the QP warm start is rebuilt)."""
        if self.algorithm is None:
            return None
        return (self.algorithm.get_state(), list(self.reference.history), self.failures)

    def set_internal_state(self, state: Any) -> None:
        """Restore what :meth:`get_internal_state` saved."""
        if state is None or self.algorithm is None:
            return
        algo_state, history, self.failures = state
        self.algorithm.set_state(algo_state)
        self.reference.history = list(history)
