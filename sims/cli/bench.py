"""``cdpr-fcn bench``: per-cycle compute times (sims.experiments.bench)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import emit, robot_fmus


def _cmd_bench(args: argparse.Namespace) -> int:
    from sims.experiments.bench import run_bench, run_robot_bench

    if args.robot:
        if args.only:
            raise ValueError("--robot gives the per-robot figures: leave out --only")
        robots = [robot_fmus(path, None) for path in args.robot]
        reference = None if args.no_reference else robot_fmus(None, None)
        result = run_robot_bench(robots, cycles=args.cycles, reference=reference)

        def text(res: dict[str, Any]) -> str:
            lines = []
            rows = ([res["reference"]] if "reference" in res else []) + res["robots"]
            for row in rows:
                lines.append(f"{row['robot']} (m = {row['m']}, n = {row['n']}):")
                ratio = row.get("ratio_to_reference", {})
                for k in ("fcn_step_us", "fcn_native_step_us", "plant_step_us", "cosim_rtf"):
                    extra = f"   ({ratio[k]:.3g} x the reference)" if k in ratio else ""
                    lines.append(f"{k:>22}: {row[k]}{extra}")
            lines.append(f"{'machine':>22}: {res['machine']}")
            return "\n".join(lines)

        emit(result, args.json, text)
        return 0
    result = run_bench(cycles=args.cycles, only=args.only, soak_s=args.soak_s)

    def text(res: dict[str, Any]) -> str:
        return "\n".join(f"{k:>22}: {v}" for k, v in res.items() if k != "machine") + (
            f"\n{'machine':>22}: {res['machine']}"
        )

    emit(result, args.json, text)
    return 0


def register(sub: Any) -> None:
    """Add ``bench`` to the subcommands."""
    b = sub.add_parser(
        "bench",
        help="measure per-cycle compute times (median over many runs)",
        description="Benchmarks: median wall time over many repetitions. The "
        "machine is noted; compare ratios within one run.",
    )
    b.add_argument("--cycles", type=int, default=10_000, help="repetitions per benchmark")
    b.add_argument(
        "--only", action="append", metavar="NAME", help="run only this benchmark (repeatable)"
    )
    b.add_argument(
        "--blas-threads",
        type=int,
        metavar="N",
        help="BLAS threads (default: the machine's; 1 times each controller on one core, as a "
        "PLC runs it: it slows the MPC's larger matrix products, not the FCN)",
    )
    b.add_argument(
        "--soak-s",
        type=float,
        default=3600.0,
        metavar="S",
        help="simulated seconds of --only soak (the FCN loop at rest; default one hour)",
    )
    b.add_argument(
        "--robot",
        action="append",
        metavar="FILE",
        help="give fcn_step_us, fcn_native_step_us, plant_step_us and cosim_rtf for this robot "
        "(repeatable; its FMUs built into build/fmus-<sha8>), with the IPAnema Mini measured in "
        "the same run as the reference (ratio_to_reference)",
    )
    b.add_argument(
        "--no-reference",
        action="store_true",
        help="with --robot: do not measure the Mini as the reference",
    )
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_cmd_bench)
