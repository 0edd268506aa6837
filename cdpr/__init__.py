"""cdpr: robot description, kinematics, structure matrix and wrench-feasible workspace of
cable-driven parallel robots. numpy/scipy, with the per-cycle kernels compiled by numba
(:mod:`cdpr.jit`); no FMI in here."""

from .kinematics import (
    KINEMATIC_MODELS,
    Kinematics,
    check_model,
    forward_kinematics,
    inverse_kinematics,
    length_jacobian,
    structure_matrix,
)
from .pose import angular_velocity_matrix, cardan_angles, rotation_matrix, split_pose
from .robot import (
    IPANEMA_MINI_FILE,
    MOTIONS,
    ROBOT_FILES,
    Robot,
    RobotFileError,
    ipanema_mini,
    load_robot,
    shipped_robot,
)

# Trajectory end points of Eq. 21 (m), all at orientation R = I: the positions of the IPAnema
# Mini's named points (its robot file's [points] table r0..r3).
POSITIONS: dict[str, tuple[float, float, float]] = {
    key: (float(pose[0]), float(pose[1]), float(pose[2]))
    for key, pose in ipanema_mini().points.items()
}
R0, R1, R2, R3 = (POSITIONS[k] for k in ("r0", "r1", "r2", "r3"))

__all__ = [
    "Robot",
    "RobotFileError",
    "ipanema_mini",
    "load_robot",
    "check_model",
    "IPANEMA_MINI_FILE",
    "MOTIONS",
    "ROBOT_FILES",
    "shipped_robot",
    "Kinematics",
    "KINEMATIC_MODELS",
    "inverse_kinematics",
    "forward_kinematics",
    "length_jacobian",
    "structure_matrix",
    "rotation_matrix",
    "cardan_angles",
    "angular_velocity_matrix",
    "split_pose",
    "POSITIONS",
]
