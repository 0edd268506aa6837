"""``cdpr-fcn robot``: the robot-as-data commands.

``cdpr-fcn robot check FILE [--json]`` checks a robot file at its home pose
(:func:`cdpr.check.check_robot`, with FCN's stationary forces of
:func:`fcn_fmu.stationary.stationary_forces` passed in, since cdpr cannot import fcn_fmu); each
problem is one line on stderr naming the field, and an error exits with 2.
``cdpr-fcn robot import-caspr BODIES.xml CABLES.xml [--cable-set ID] [--out FILE.toml]`` turns a
CASPR model into a robot file (:mod:`cdpr.caspr`), checks what it wrote and prints it (or its
path).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .common import emit

__all__ = ["register", "fcn_stationary", "check_file", "plant_table_problems"]


def fcn_stationary(p_scale: float | None = None) -> Any:
    """FCN's stationary forces as :data:`cdpr.check.Stationary`: (A^T, g, f_ref, f_min, f_max)
    -> f, with Eq. 12's slope ``p_scale`` (default the paper's, the controller's start value)."""
    from fcn_fmu.algorithm import PAPER_GAINS
    from fcn_fmu.stationary import stationary_forces

    slope = PAPER_GAINS["p_scale"] if p_scale is None else float(p_scale)

    def stationary(
        AT: np.ndarray, g: np.ndarray, f_ref: float, f_min: float, f_max: float
    ) -> np.ndarray:
        return stationary_forces(AT, g, f_ref, f_min, f_max, slope).f

    return stationary


def _forces(f: list[float] | None) -> str:
    return "-" if f is None else "[" + ", ".join(f"{v:.4g}" for v in f) + "] N"


def _text(res: dict[str, Any]) -> str:
    lines = [
        f"robot check: {res['name']} ({res['source']})",
        f"  m = {res['m']} cables, n = {res['n']} DoF ({res['motion']}), nullspace dimension "
        f"m - n = {res['nullspace_dim']}",
        "  home pose: [" + ", ".join(f"{v:g}" for v in res["home"]) + "] (m, rad)",
    ]
    if res["lengths"] is not None:
        lines.append(
            "  cable lengths at home: [" + ", ".join(f"{v:.4f}" for v in res["lengths"]) + "] m"
        )
    if res["condition"] is not None:
        lines.append(f"  condition number of A^T at home (dimensionless): {res['condition']:.4g}")
    if res["margin"] is not None:
        verdict = "yes" if res["wrench_feasible"] else "NO"
        lines.append(
            f"  wrench-feasible at home: {verdict} (best distribution {res['margin']:.4g} N from "
            f"the nearest limit of [{res['f_min']:g}, {res['f_max']:g}] N)"
        )
    lines.append(
        f"  pretension at home, IK (nearest to f_ref = {res['f_ref']:g} N): {_forces(res['f_ik'])}"
    )
    lines.append(f"  pretension at home, FCN stationary: {_forces(res['f_fcn'])}")
    if res["points"]:
        shown = {True: "feasible", False: "not wrench-feasible", None: "cable model undefined"}
        lines.append(
            "  named points: " + ", ".join(f"{k} {shown[v]}" for k, v in res["points"].items())
        )
    motion = res.get("default_motion") or {}
    if motion:
        where = (
            f"leaves the wrench-feasible workspace {motion['border']:.4g} m from home"
            + (" (declared)" if motion["declared"] else " (NOT declared)")
            if motion["leaves_workspace"]
            else "stays in the wrench-feasible workspace"
        )
        lines.append(
            f"  default motion (Trajectory.fmu): home -> {motion['goal']}, "
            f"{motion['length']:.4g} m; {where}"
        )
    n_err = sum(p["severity"] == "error" for p in res["problems"])
    lines.append(
        "  no problems"
        if not res["problems"]
        else f"  {len(res['problems'])} problem(s), {n_err} error(s): see stderr"
    )
    return "\n".join(lines)


def _report_problems(prog: str, problems: list[dict[str, Any]]) -> int:
    for p in problems:
        print(f"{prog}: {p['severity']}: {p['field']}: {p['message']}", file=sys.stderr)
    return 2 if any(p["severity"] == "error" for p in problems) else 0


def plant_table_problems(robot: Any) -> list[dict[str, Any]]:
    """The robot file's plant tables ([drive], [sensor], [model_errors]) read as the plant
    reads them (:mod:`plant_fmu.config`): each refusal as an error problem naming the table
    (cdpr's check cannot import the plant)."""
    from plant_fmu.config import drive_from_robot, errors_from_robot, sensor_from_robot
    from plant_fmu.errors import PlantError

    problems = []
    for table, read in (
        ("drive", drive_from_robot),
        ("sensor", sensor_from_robot),
        ("model_errors", errors_from_robot),
    ):
        try:
            read(robot)
        except (PlantError, ValueError, TypeError) as exc:
            message = str(exc).removeprefix(f"{robot.source} ").removeprefix(f"{robot.source}: ")
            problems.append({"field": table, "message": message, "severity": "error"})
    return problems


def check_file(path: str | Path, kinematics: str = "pulley") -> dict[str, Any]:
    """``robot check`` of a robot file: :func:`cdpr.check.check_robot` at home with FCN's
    stationary forces, and the plant tables read as the plant reads them (JSON form; ``ok``
    False on any error)."""
    from cdpr import Robot
    from cdpr.check import check_robot

    robot = Robot.from_file(path)
    res = check_robot(robot, fcn_stationary(), model=kinematics).to_dict()
    extra = plant_table_problems(robot)
    res["problems"] += extra
    res["ok"] = res["ok"] and not extra
    return res


def _cmd_check(args: argparse.Namespace) -> int:
    res = check_file(args.file, args.kinematics)
    emit(res, args.json, _text)
    return _report_problems(args.prog, res["problems"])


def _cmd_import(args: argparse.Namespace) -> int:
    import tomllib

    from cdpr import Robot
    from cdpr.caspr import caspr_to_toml

    text = caspr_to_toml(args.bodies, args.cables, cable_set=args.cable_set, name=args.name)
    # what was written must load and pass the check (else: the problems, exit 2)
    robot = Robot.from_dict(tomllib.loads(text), source=args.out or "<import>")
    from cdpr.check import check_robot

    check = check_robot(robot, fcn_stationary()).to_dict()
    check["problems"] += plant_table_problems(robot)
    check["ok"] = check["ok"] and not any(p["severity"] == "error" for p in check["problems"])
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    result = {
        "out": args.out,
        "name": robot.name,
        "m": robot.m,
        "n": robot.n,
        "motion": robot.motion,
        "check": check,
    }
    if args.json:
        emit(result, True, str)
    elif args.out:
        print(
            f"{args.out}: {robot.name}, m = {robot.m}, n = {robot.n} ({robot.motion}); "
            f"robot check: {'ok' if check['ok'] else 'problems (see stderr)'}"
        )
    else:
        sys.stdout.write(text)
    return _report_problems(args.prog, check["problems"])


def register(sub: Any) -> None:
    """Add ``robot`` (``check``, ``import-caspr``) to the subcommands."""
    from cdpr.kinematics import KINEMATIC_MODELS

    p = sub.add_parser(
        "robot",
        help="check a robot file; import a CASPR model",
        description="Robot descriptions (docs/robot-file.md): check one at its home pose, or "
        "write one from a CASPR model (docs/caspr-import.md).",
    )
    rsub = p.add_subparsers(dest="robot_command", required=True, metavar="SUBCOMMAND")
    c = rsub.add_parser(
        "check",
        help="m, n, nullspace, pretension, wrench feasibility and cable lengths at home",
        description="Load FILE and report at its home pose: m, n, the nullspace dimension "
        "m - n, the cable lengths, whether home is wrench-feasible (Eqs. 3, 4, exact LP), the "
        "IK pretension (forces of Eq. 3 nearest to f_ref) and FCN's stationary forces. Each "
        "problem is one line on stderr naming the field; an error (infeasible home, m <= n, "
        "coincident anchors, singular A^T at home, IK pretension outside the limits) exits "
        "with 2.",
    )
    c.add_argument("file", metavar="FILE", help="robot TOML file")
    c.add_argument("--kinematics", choices=KINEMATIC_MODELS, default="pulley")
    c.add_argument("--json", action="store_true", help="one JSON object on stdout")
    c.set_defaults(func=_cmd_check)

    i = rsub.add_parser(
        "import-caspr",
        help="write a robot file from a CASPR model (bodies + cables XML)",
        description="Convert a single-body CASPR model (joint SPATIAL, SPATIAL_EULER_XYZ, "
        "SPATIAL_QUATERNION or PLANAR_XY; ideal cables) into a robot file. Values CASPR does "
        "not carry get the documented defaults, marked '# DEFAULT' in the file. A model that "
        "cannot be represented is refused with one line naming the element. The result is "
        "checked as by 'robot check'.",
    )
    i.add_argument("bodies", metavar="BODIES.xml", help="CASPR *_bodies.xml")
    i.add_argument("cables", metavar="CABLES.xml", help="CASPR *_cables.xml")
    i.add_argument(
        "--cable-set", metavar="ID", help="cable set id (default: the file's default_cable_set)"
    )
    i.add_argument("--name", help="robot name (default: the CASPR link's name)")
    i.add_argument("--out", metavar="FILE.toml", help="write here (default: print the file)")
    i.add_argument("--json", action="store_true", help="one JSON object on stdout")
    i.set_defaults(func=_cmd_import)
