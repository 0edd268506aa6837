"""What every command shares: output (``--json``: one object on stdout), the FMU directory."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "emit",
    "json_default",
    "robot_from",
    "fmu_dir",
    "robot_fmus",
    "check_fmu_file",
    "stdout_to_stderr",
]


def robot_from(path: str | None):
    from cdpr import Robot, ipanema_mini

    return Robot.from_file(path) if path else ipanema_mini()


def emit(result: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    if as_json:
        json.dump(result, sys.stdout, default=json_default)
        sys.stdout.write("\n")
    else:
        print(text(result))


def json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def fmu_dir(path: str | Path, robot: Any = None, *, explicit: bool = True) -> Path:
    """The FMU directory, built first if it lacks an FMU of the closed loop, and rebuilt if
    ``cdpr-fcn build`` wrote it from other sources (an older checkout: its FMUs would not
    match this code's interface).

    ``robot``: a :class:`cdpr.Robot` (None: the IPAnema Mini): the FMUs are built for it
    (``build_all(out, robot.source)``). FMUs built for another robot (the robot file bundled in
    CdprPlant.fmu, :func:`sims.experiments.scenarios.built_for`) are refused in a directory the
    user named (``explicit``) and rebuilt in the robot's own build directory."""
    from sims.cosim.build import build_all, is_stale
    from sims.experiments.scenarios import built_for, is_mini

    out = Path(path)
    robot_file = None if is_mini(robot) else str(Path(robot.source).resolve())
    needed = ("Trajectory.fmu", "FcnController.fmu", "CdprPlant.fmu")
    rebuild = None
    if not all((out / n).is_file() for n in needed):
        rebuild = f"cdpr-fcn: FMUs missing in {out}: building them"
    elif is_stale(out):
        rebuild = f"cdpr-fcn: FMUs in {out} were built from other sources: rebuilding"
    elif not built_for(robot, out):
        if explicit:
            name = "the IPAnema Mini" if robot_file is None else robot.source
            raise ValueError(
                f"the FMUs in {out} were built for another robot than {name}: build them with "
                f"`cdpr-fcn build{'' if robot_file is None else ' --robot ' + robot.source} "
                "--out DIR`, or leave out --fmu-dir to use the robot's own build directory"
            )
        rebuild = f"cdpr-fcn: FMUs in {out} were built for another robot: rebuilding"
    if rebuild:
        print(rebuild + (f" for {robot.name}" if robot_file else ""), file=sys.stderr)
        build_all(out, robot_file)
    return out


def robot_fmus(robot_file: str | None, fmu_dir_option: str | None) -> tuple[Any, Path]:
    """``--robot FILE`` and ``--fmu-dir DIR`` of a command that runs the loop: the robot (the
    IPAnema Mini without a file) and its built FMU directory, by default ``build/fmus`` for the
    Mini and ``build/fmus-<sha8>`` (the robot file's content hash) for another robot."""
    from sims.experiments.scenarios import DEFAULT_FMU_DIR, robot_fmu_dir

    robot = robot_from(robot_file)
    directory = fmu_dir_option or robot_fmu_dir(robot, DEFAULT_FMU_DIR)
    return robot, fmu_dir(directory, robot, explicit=fmu_dir_option is not None)


def check_fmu_file(path: str, option: str) -> None:
    """An FMU the user named: it must exist and be a zip archive (ValueError naming it)."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no FMU {path} (given as {option})")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{option} {path} is not an FMU (not a zip archive)")


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 (and ``sys.stdout``) to stderr for the block.

    For ``--json``: the FMUs' Python code and the local cluster's worker processes (which
    inherit the descriptor) then cannot write to stdout, which carries only the JSON object.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
