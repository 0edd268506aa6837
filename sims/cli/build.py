"""``cdpr-fcn build``: every FMU of the project, validated; each file written is reported."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import emit


def _line(f: dict[str, Any]) -> str:
    if f["valid"] is None:
        return f"wrote {f['file']} ({f['kind']}, {f['checks']})"
    if f["valid"]:
        return f"wrote {f['file']}: valid ({f['checks']}: no problem)"
    return f"wrote {f['file']}: INVALID ({f['checks']}): " + "; ".join(f["problems"])


def _cmd_build(args: argparse.Namespace) -> int:
    from sims.cosim.build import build_all_files

    if args.robot:  # a robot the FMUs could not serve stops here, before anything is written
        from .robot import check_file

        errors = [p for p in check_file(args.robot)["problems"] if p["severity"] == "error"]
        for p in errors:
            print(f"{args.prog}: robot check: {p['field']}: {p['message']}", file=sys.stderr)
        if errors:
            print(
                f"{args.prog}: {args.robot}: {len(errors)} error(s) in the robot check; "
                "no FMU built",
                file=sys.stderr,
            )
            return 2

    files = [
        {
            "file": str(f.file),
            "kind": f.kind,
            "valid": f.valid,
            "checks": f.checks,
            "problems": list(f.problems),
        }
        for f in build_all_files(Path(args.out), args.robot)
    ]
    result = {"files": files, "fmus": [f["file"] for f in files if f["kind"] == "fmu"]}
    emit(result, args.json, lambda r: "\n".join(_line(f) for f in r["files"]))
    return 0 if all(f["valid"] is not False for f in files) else 2


def register(sub: Any) -> None:
    """Add ``build`` to the subcommands."""
    bl = sub.add_parser(
        "build",
        help="build the project's FMUs",
        description="Build every FMU of the project (FMI 2.0 co-simulation), each validated with "
        "fmpy validate, the loops' system structures (DIR/CdprFcn.ssd, DIR/CdprMpc.ssd), their "
        "interface sheets (DIR/<Model>.md) and the SSP archive of the "
        "closed loop (DIR/CdprFcn.ssp, validated); nothing is written outside DIR. Prints each "
        "file written and its validation; --json: files = [{file, kind, valid, checks, "
        "problems}].",
    )
    bl.add_argument("--out", default="build/fmus", metavar="DIR")
    bl.add_argument(
        "--robot",
        metavar="FILE",
        help="robot file (docs/robot-file.md) every FMU is generated for: m-sized ports and the "
        "start values from the file (each FMU records the robot's name and the file's SHA-256 "
        "in its modelDescription and interface sheet; the Python FMUs carry the file as "
        "resources/robot.toml); also the loops DIR/CdprFcn.ssd, DIR/CdprMpc.ssd and the SSP for "
        "it; default: the shipped IPAnema Mini",
    )
    bl.add_argument("--json", action="store_true", help="print one JSON object")
    bl.set_defaults(func=_cmd_build)
