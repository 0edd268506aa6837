"""``cdpr-fcn study --robot FILE``: the paper's Section 4 method on the user's robot
(sims.experiments.study), with report.md and figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import emit, robot_fmus, robot_from, stdout_to_stderr


def _cmd_study(args: argparse.Namespace) -> int:
    from plant_fmu import PRESETS
    from sims.experiments.scenarios import Settings, check_preset
    from sims.experiments.study import payload_mass, run_study

    robot = robot_from(args.robot)
    if args.preset is not None:  # checked before anything is built
        if args.preset not in PRESETS:
            raise ValueError(
                f"unknown plant preset {args.preset!r}: use --preset with one of "
                f"{', '.join(sorted(PRESETS))}"
            )
        check_preset(args.preset, robot)
    payload_mass(robot)  # a robot whose home is infeasible stops here, before the build
    # (a robot whose cables carry no payload gets None and the reason: the test is skipped)
    log = (lambda msg: print(msg, file=sys.stderr)) if args.json else print
    with stdout_to_stderr() if args.json else _nothing():
        robot, directory = robot_fmus(args.robot, args.fmu_dir)
        settings = Settings(fmu_dir=directory, preset=args.preset, robot=robot, progress=False)
        out = Path(args.out)
        study = run_study(settings, out, quick=args.quick, gains=args.gains, log=log)
    result = {
        "report": str(out / "report.md"),
        "robot": study["robot"]["name"],
        "m": study["robot"]["m"],
        "n": study["robot"]["n"],
        "payload_kg": study["payload"]["mass_kg"],
        "disturbance_skipped": study["payload"].get("skipped"),
        "gains_used": study["gains_used"],
        "borders_mm": {b["point"]: b["border_mm"] for b in study["borders"]},
        "headline": study["headline"],
        "fcn_keeps_p_better": study["verdict"]["p"]["fcn_better"],
        "fcn_keeps_force_level_better": study["verdict"]["force_level"]["fcn_better"],
        "statement": study["verdict"]["statement"],
        "wall_s": study["wall_s"],
    }

    def text(r: dict[str, Any]) -> str:
        lines = [f"study of {r['robot']} (m = {r['m']}, n = {r['n']}): {r['report']}"]
        lines.append(f"{'point':>8} {'':>4} {'p':>8} {'p_w':>8} {'f_dev N':>9} {'f_dev_w N':>9}")
        for point, cell in r["headline"].items():
            for ctrl in ("ik", "fcn"):
                c = cell[ctrl]
                failed = c["p"] is None  # the "_w" figures alone are None: no payload placed
                lines.append(
                    f"{point:>8} {ctrl.upper():>4} "
                    + " ".join(
                        f"{_cell(c[k], failed):>{w}}"
                        for k, w in (("p", 8), ("p_w", 8), ("f_dev", 9), ("f_dev_w", 9))
                    )
                )
        if r["disturbance_skipped"]:
            lines.append(
                f"disturbance test skipped (held without payload): {r['disturbance_skipped']}"
            )
        lines += [r["statement"], f"wall time {r['wall_s']:.1f} s"]
        return "\n".join(lines)

    emit(result, args.json, text)
    return 0


def _cell(v: float | None, failed: bool) -> str:
    if v is None:
        return "failed" if failed else "-"
    return format(v, ".4g")


class _nothing:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def register(sub: Any) -> None:
    """Add ``study`` to the subcommands."""
    s = sub.add_parser(
        "study",
        help="the paper's Section 4 method on your robot: report.md with figures",
        description="For the robot file: the wrench-feasible border along the lines from home "
        "through its named points, the PID tuning of Section 3.4 on its plant, the disturbance "
        "test (a payload placed and removed) at each named point and the line experiments "
        "(static and three speeds) for IK and FCN, and a verdict computed from the runs "
        "whether FCN keeps p and the force level better than IK. Writes DIR/report.md, "
        "figures and study.json.",
    )
    s.add_argument("--robot", metavar="FILE", help="robot TOML file (default: the IPAnema Mini)")
    s.add_argument("--out", default="out/study", metavar="DIR", help="where report.md goes")
    s.add_argument(
        "--quick",
        action="store_true",
        help="two disturbance points, the shortest line, short holds (well under a minute)",
    )
    s.add_argument(
        "--gains",
        choices=("tuned", "paper"),
        default="tuned",
        help="FCN gains of the runs: tuned on this robot (default; the paper's if the tuned "
        "design's check does not settle) or the paper's (no tuning)",
    )
    s.add_argument(
        "--fmu-dir",
        metavar="DIR",
        help="the robot's FMUs (default build/fmus for the Mini, build/fmus-<sha8> otherwise; "
        "built if missing)",
    )
    s.add_argument(
        "--preset",
        default=None,
        help="plant model-error preset (default: table2 on the Mini, none on another robot; "
        "table2 is refused there)",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=_cmd_study)
