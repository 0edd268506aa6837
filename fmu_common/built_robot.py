"""The robot an FMU was built for.

``cdpr-fcn build --robot FILE`` (:mod:`sims.cosim.build`) copies the robot file into every Python
FMU's ``resources/`` folder as :data:`BUILT_ROBOT_FILE` and runs pythonfmu's builder with the
environment variable :data:`BUILD_ROBOT_ENV` naming it, so that the slave's interface (m-sized
ports, start values) is generated for that robot. A default build (no ``--robot``) bundles the
shipped IPAnema Mini file.

The resources folder is where this bundled ``fmu_common`` package lives
(``Path(__file__).parents[1]``). In the source tree that is the project root, which has no
``robot.toml``: there the environment variable decides (the build), else the Mini.

``cdpr`` is imported lazily: the package is bundled into FMUs that may not bundle ``cdpr``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import cdpr

__all__ = ["BUILT_ROBOT_FILE", "BUILD_ROBOT_ENV", "built_robot_path", "built_robot"]

BUILT_ROBOT_FILE = "robot.toml"  # in the FMU's resources folder
BUILD_ROBOT_ENV = "CDPR_FCN_BUILD_ROBOT"

# (path, mtime_ns, size) -> Robot: one Robot object per file version and process (a Robot hashes
# by identity; the slaves ask at every instantiate)
_CACHE: dict[tuple[str, int, int], cdpr.Robot] = {}


def _resources() -> Path:
    return Path(__file__).resolve().parents[1]


def built_robot_path() -> Path | None:
    """The robot file this FMU was built for, or None for the shipped IPAnema Mini.

    ``<resources>/robot.toml`` if the FMU has one; else (the source tree, at build time) the file
    named by ``CDPR_FCN_BUILD_ROBOT`` if set and non-empty; else None.

    Raises
    ------
    cdpr.RobotFileError
        ``CDPR_FCN_BUILD_ROBOT`` names a file that does not exist (a robot was given: never
        fall back to the Mini).
    """
    bundled = _resources() / BUILT_ROBOT_FILE
    if bundled.exists():
        return bundled
    named = os.environ.get(BUILD_ROBOT_ENV, "")
    if not named:
        return None
    path = Path(named).resolve()
    if not path.is_file():
        from cdpr import RobotFileError

        raise RobotFileError(f"{BUILD_ROBOT_ENV}={named!r}: robot file not found: {path}")
    return path


def built_robot() -> cdpr.Robot:
    """The robot this FMU was built for: <resources>/robot.toml of the FMU (the build copies the
    robot file there), or at build time the file named by the environment variable
    CDPR_FCN_BUILD_ROBOT; else the shipped IPAnema Mini (a default build).

    Returns
    -------
    cdpr.Robot
        The same object for the same file version within one process.

    Raises
    ------
    cdpr.RobotFileError
        The robot file is missing, unreadable or invalid; the message names the file.
    """
    from cdpr import RobotFileError, ipanema_mini
    from cdpr.robot import Robot

    path = built_robot_path()
    if path is None:
        return ipanema_mini()
    try:
        st = path.stat()
    except OSError as exc:
        raise RobotFileError(f"built robot file {path}: cannot read it: {exc}") from None
    key = (str(path), st.st_mtime_ns, st.st_size)
    robot = _CACHE.get(key)
    if robot is None:
        try:
            robot = Robot.from_file(path)
        except OSError as exc:  # e.g. permission denied: from_file maps only a missing file
            raise RobotFileError(f"built robot file {path}: cannot read it: {exc}") from None
        _CACHE[key] = robot
    return robot
