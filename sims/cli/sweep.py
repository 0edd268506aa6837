"""``cdpr-fcn sweep``: parameter sweeps on Dask (sims.experiments.sweep, docs/sweeps.md)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .common import emit, fmu_dir, stdout_to_stderr


def register(sub: Any) -> None:
    """``cdpr-fcn sweep SPEC.toml``: a parameter sweep on Dask (sims/experiments/sweep/,
    docs/sweeps.md)."""

    def _cmd_sweep(args: argparse.Namespace) -> int:
        result = cli_run(args, prepare_fmus=_prepare, log=lambda m: print(m, file=sys.stderr))
        emit(result, args.json, cli_text)
        return 0

    s = sub.add_parser(
        "sweep",
        help="a grid or random sweep of an experiment over parameters, on Dask",
        description="Run every point of SPEC.toml (a grid or a seeded random sample over an "
        "experiment's arguments, the controller and FMU parameters, docs/sweeps.md) as one "
        "co-simulation each on a Dask cluster: local worker processes by default, or an existing "
        "cluster. Results: DIR/results.csv (one row per point, failures with their error), "
        "DIR/plots/*.png, and DIR/points/ID.json, from which a rerun resumes.",
    )
    s.add_argument(
        "spec", metavar="SPEC.toml", help="a spec file, or a shipped spec: workspace, robustness"
    )
    s.add_argument(
        "--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://HOST:8786)"
    )
    s.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default 2; one thread each)",
    )
    s.add_argument(
        "--robot",
        metavar="FILE",
        help="robot TOML file (default: the IPAnema Mini): every point runs FMUs built for it "
        "(build/fmus-<sha8 of the file> unless --fmu-dir is given), positions and targets are "
        "its named points or x,y,z, every metric is judged by its limits and f_ref; presets "
        "made for another robot (table2) and the MPC are refused",
    )
    s.add_argument(
        "--out",
        metavar="DIR",
        help="default: out/sweeps/<spec name> (another robot: out/sweeps/<spec name>-<sha8>)",
    )
    s.add_argument(
        "--fmu-dir",
        default=None,
        metavar="DIR",
        help="the FMUs (built there once if missing; workers never build; default build/fmus, "
        "another robot: build/fmus-<sha8>)",
    )
    s.add_argument(
        "--retry-failed", action="store_true", help="rerun the points that failed before"
    )
    s.add_argument(
        "--quick",
        action="store_true",
        help="a smoke test: the first value of each grid axis but controller, 2 random samples, "
        "shortened runs (docs/sweeps.md); results of their own, default out/sweeps/<name>-quick",
    )
    s.add_argument(
        "--compare-serial",
        action="store_true",
        help="benchmark: run every point, then again on one worker in a fresh cache, and report "
        "speedup = serial wall / parallel wall",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=_cmd_sweep)


def _prepare(directory: str | None, robot: Any = None) -> Path:
    """The sweep's FMU directory, built for ``robot`` if needed (:func:`sims.cli.common.fmu_dir`;
    ``directory`` None: the robot's own build directory)."""
    from sims.experiments.scenarios import DEFAULT_FMU_DIR, robot_fmu_dir

    if directory is None:
        return fmu_dir(robot_fmu_dir(robot, DEFAULT_FMU_DIR), robot, explicit=False)
    return fmu_dir(directory, robot)


def cli_run(
    args: Any,
    prepare_fmus: Callable[..., Path] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """``cdpr-fcn sweep``: the spec ``args.spec`` (a file, or a shipped spec's name),
    ``--robot`` (checked against the spec before anything is built,
    :func:`sims.experiments.sweep.for_robot`), ``--scheduler``, ``--workers``, ``--out``,
    ``--fmu-dir`` (built once by ``prepare_fmus(fmu_dir)``, or for another robot than the Mini
    ``prepare_fmus(fmu_dir, robot)``, if missing), ``--retry-failed``, ``--quick``,
    ``--compare-serial``, ``--json``.
    """
    from sims.experiments.scenarios import DEFAULT_FMU_DIR, is_mini, robot_fmu_dir, robot_hash
    from sims.experiments.sweep import for_robot, load_spec, quick_spec, resolve_spec, run_sweep

    from .common import robot_from

    for name in ("distributed", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.WARNING)
    spec = load_spec(resolve_spec(args.spec))
    if getattr(args, "quick", False):
        spec = quick_spec(spec)
    robot = robot_from(getattr(args, "robot", None))
    mini = is_mini(robot)
    spec = for_robot(spec, robot)  # refusals (preset, MPC, points) before any build
    if args.workers is not None and args.workers < 1:
        raise ValueError("--workers must be >= 1")
    workers = args.workers or 2
    if args.out:
        out = Path(args.out)
    else:
        out = Path("out/sweeps") / (spec.name if mini else f"{spec.name}-{robot_hash(robot)[:8]}")
    redirect = stdout_to_stderr() if args.json else contextlib.nullcontext()
    with redirect:
        if mini:
            directory = args.fmu_dir or str(DEFAULT_FMU_DIR)
            fmu_dir = prepare_fmus(directory) if prepare_fmus else Path(directory)
        elif prepare_fmus:
            fmu_dir = prepare_fmus(args.fmu_dir, robot)
        else:
            fmu_dir = Path(args.fmu_dir or robot_fmu_dir(robot, DEFAULT_FMU_DIR))
        if args.scheduler and args.workers:
            (log or (lambda m: print(m, file=sys.stderr)))(
                "sweep: --workers is ignored with --scheduler"
            )
        return run_sweep(
            spec,
            fmu_dir,
            out,
            scheduler=args.scheduler,
            workers=workers,
            retry_failed=args.retry_failed,
            log=log,
            compare_serial=getattr(args, "compare_serial", False),
        )


def cli_text(r: Mapping[str, Any]) -> str:
    """The human-readable summary of a sweep."""
    rate = "" if r["points_per_min"] is None else f", {r['points_per_min']:.1f} points/min"
    on = f" on {r['robot']} (limits {r['f_min']:g}-{r['f_max']:g} N, f_ref {r['f_ref']:g} N)"
    lines = [
        f"sweep {r['spec']} ({r['experiment']}){on if 'robot' in r else ''}: "
        f"{r['points']} points: {r['done']} done, "
        f"{r['failed']} failed, {r['skipped']} from the cache; {r['wall_s']:.1f} s on "
        f"{r['workers']} worker(s){rate}",
        f"table: {r['table']} ({r['rows_ok']} ok, {r['rows_failed']} failed)",
        f"FMU instances created by the workers: {r['instantiated']} (reused, reset, across points)",
    ]
    lines += [f"plot: {p}" for p in r["plots"]]
    if r.get("speedup") is not None:
        same = "the same results" if r["serial_equal"] else "DIFFERENT results"
        lines.append(
            f"speedup {r['speedup']:.2f} on {r['workers']} workers: one worker took "
            f"{r['serial_wall_s']:.1f} s ({same}); points alone {r['speedup_compute']:.2f}"
        )
    return "\n".join(lines)
