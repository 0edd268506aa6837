"""``cdpr-fcn workspace`` and ``cdpr-fcn figure``: the wrench-feasible workspace (Figure 5) and the
paper's illustrative figures."""

from __future__ import annotations

import argparse
from typing import Any

from .common import emit, robot_from


def _robot_report(robot: Any, kinematics: str, method: str, mass: float | None) -> dict[str, Any]:
    """The border along the lines from the robot's home through its named points: JSON keys
    the point names (mm, 0.1 mm; None: feasible up to the frame), ``line_end_mm`` their
    distances from home, ``kinematics``, ``method``, ``mass``."""
    from sims.experiments.study import border_lines

    rows = border_lines(robot, kinematics, method, mass)
    out: dict[str, Any] = {
        b["point"]: None if b["border_mm"] is None else round(b["border_mm"], 1) for b in rows
    }
    out.update(
        kinematics=kinematics,
        method=method,
        mass=float(robot.mass if mass is None else mass),
        line_end_mm={b["point"]: round(b["line_mm"], 1) for b in rows},
    )
    return out


def _cmd_gain_map(args: argparse.Namespace) -> int:
    from sims.experiments.gain_map import gain_map, loop_margin_db
    from sims.experiments.scenarios import robot_home

    from .common import robot_fmus

    robot = robot_from(args.robot)
    margin_db = args.margin_db
    if margin_db is None:  # the tuning procedure's step on this robot's plant
        _, directory = robot_fmus(args.robot, args.fmu_dir)
        margin_db = loop_margin_db(directory, tuple(float(v) for v in robot_home(robot)[:3]))
    result = gain_map(robot, margin_db, 0.0 if args.mass is None else args.mass)
    if args.plot:
        from sims.experiments.figures import plot_gain_map

        plot_gain_map(robot, result, args.plot)
        result["plot"] = str(args.plot)

    def text(res: dict[str, Any]) -> str:
        margin = "infinite"
        if res["margin"] is not None:
            margin = f"{res['margin']:.2f} ({margin_db:.1f} dB)"
        lines = [
            f"gain of Algorithm 2 at FCN's stationary state on {robot.name} (payload "
            f"{res['mass']:g} kg): max {res['gain_max']:.2f}; the paper's gains' margin "
            f"{margin}; above it at {100 * res['unstable_fraction']:.0f} % of {res['points']} "
            "poses",
        ]
        for name, line in res["lines"].items():
            first = line["first_unstable_mm"]
            lines.append(
                f"  home -> {name} ({line['line_mm']:.0f} mm): max gain {line['gain_max']:.2f}, "
                + ("never above the margin" if first is None else f"above it from {first:.0f} mm")
            )
        return "\n".join(lines)

    emit(result, args.json, text)
    return 0


def _cmd_workspace(args: argparse.Namespace) -> int:
    from cdpr.workspace import workspace_report
    from sims.experiments.scenarios import is_mini

    if args.gain_map:
        return _cmd_gain_map(args)
    robot = robot_from(args.robot)
    mini = is_mini(robot)
    if mini:  # the paper's lines r0 -> r1, r2, r3 with its values beside
        result = workspace_report(
            robot, kinematics=args.kinematics, method=args.method, mass=args.mass
        )
    else:
        result = _robot_report(robot, args.kinematics, args.method, args.mass)
    names = list(result["line_end_mm"])
    if args.plot:
        from sims.experiments import figures

        if mini:
            figures.plot_workspace(
                robot,
                result,
                args.plot,
                kinematics=args.kinematics,
                method=args.method,
                mass=args.mass,
            )
        else:
            rows = [
                {"point": k, "border_mm": result[k], "line_mm": result["line_end_mm"][k]}
                for k in names
            ]
            figures.plot_study_border(robot, rows, args.plot)
        result["plot"] = str(args.plot)

    def text(res: dict[str, Any]) -> str:
        lines = [
            f"wrench-feasible workspace of {robot.name} ({args.kinematics} kinematics, "
            f"{args.method}, platform mass {res['mass']:.3f} kg)",
            f"distance from {'r0' if mini else 'home'} to the workspace border along the line "
            "through:",
        ]
        if not names:
            lines.append("  (the robot file names no points other than home: [points])")
        paper = res.get("paper_mm", {}) if mini else {}
        for key in names:
            d = res[key]
            shown = ">= frame" if d is None else f"{d:7.1f} mm"
            ref = f"   (paper: {paper[key]:g} mm)" if key in paper else ""
            lines.append(f"  {key}: {shown}{ref}")
        if "plot" in res:
            lines.append(f"plot written to {res['plot']}")
        return "\n".join(lines)

    emit(result, args.json, text)
    return 0


def _cmd_figure(args: argparse.Namespace) -> int:
    from sims.experiments.figures import plot_vector_field

    if args.name == "vector-field":
        plot_vector_field(args.out)
    result = {"figure": args.name, "out": str(args.out)}
    emit(result, args.json, lambda r: f"{r['figure']} written to {r['out']}")
    return 0


def register(sub: Any) -> None:
    """Add ``workspace`` and ``figure`` to the subcommands."""
    from cdpr.kinematics import KINEMATIC_MODELS

    w = sub.add_parser(
        "workspace",
        help="distance from home to the wrench-feasible workspace border along the lines through "
        "the robot's named points (the Mini: Eq. 21's r0 -> r1, r2, r3)",
        description="For the lines from the robot's home pose through its named points (the "
        "Mini: r0 through r1, r2, r3 of Eq. 21, with the paper's values), the distance in mm at "
        "which the wrench-feasible workspace (Eqs. 3, 4) ends, with the platform's weight as the "
        "external wrench. JSON keys: the point names.",
    )
    w.add_argument("--robot", metavar="FILE", help="robot TOML file (default: the IPAnema Mini)")
    w.add_argument("--kinematics", choices=KINEMATIC_MODELS, default="pulley")
    w.add_argument(
        "--method",
        choices=("lp", "closed-form", "improved-closed-form"),
        default="lp",
        help="feasibility test: exact linear program (HiGHS) or a closed-form force distribution",
    )
    w.add_argument(
        "--mass",
        type=float,
        default=None,
        metavar="KG",
        help="platform mass for the gravity wrench (default: the robot file's)",
    )
    w.add_argument("--plot", metavar="FILE.png", help="render the workspace and the lines in 3D")
    w.add_argument(
        "--gain-map",
        action="store_true",
        help="instead: the gain of Algorithm 2 at FCN's stationary state on the lines and a "
        "plane through home, beside the loop's gain margin (docs/fcn-gain.md). JSON keys "
        "gain_max, margin, unstable_fraction, lines (per point first_unstable_mm), plane",
    )
    w.add_argument(
        "--margin-db",
        type=float,
        metavar="DB",
        help="with --gain-map: the loop's gain margin (default: the paper's gains on the loop "
        "identified by `cdpr-fcn tune`'s step on the robot's plant, a 3 s co-simulation)",
    )
    w.add_argument("--fmu-dir", metavar="DIR", help="with --gain-map: the FMUs for the step")
    w.add_argument("--json", action="store_true", help="print one JSON object")
    w.set_defaults(func=_cmd_workspace)

    f = sub.add_parser(
        "figure",
        help="render a figure of the paper",
        description="Render one of the paper's illustrative figures.",
    )
    f.add_argument(
        "name",
        choices=("vector-field",),
        help="vector-field: Delta f of Eq. 13 for m = 2 (Figure 4)",
    )
    f.add_argument("--out", required=True, metavar="FILE.png")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.set_defaults(func=_cmd_figure)
