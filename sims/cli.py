"""The ``cdpr-fcn`` command line.

Every subcommand has ``--help``; those that report results take ``--json`` and then print exactly
one JSON object on stdout (diagnostics go to stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["main"]


def _robot(path: str | None):
    from cdpr import Robot, ipanema_mini

    return Robot.from_file(path) if path else ipanema_mini()


def _emit(result: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], str]) -> None:
    if as_json:
        json.dump(result, sys.stdout, default=_json_default)
        sys.stdout.write("\n")
    else:
        print(text(result))


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


# --- workspace ----------------------------------------------------------------------------------


def _cmd_workspace(args: argparse.Namespace) -> int:
    from cdpr.workspace import workspace_report

    robot = _robot(args.robot)
    result = workspace_report(robot, kinematics=args.kinematics, method=args.method, mass=args.mass)
    if args.plot:
        from sims.figures import plot_workspace

        plot_workspace(
            robot, result, args.plot, kinematics=args.kinematics, method=args.method, mass=args.mass
        )
        result["plot"] = str(args.plot)

    def text(res: dict[str, Any]) -> str:
        lines = [
            f"wrench-feasible workspace of {robot.name} ({args.kinematics} kinematics, "
            f"{args.method}, platform mass {res['mass']:.3f} kg)",
            "distance from r0 to the workspace border along the line through:",
        ]
        paper = {"r1": 155, "r2": 182, "r3": 127}
        for key in ("r1", "r2", "r3"):
            d = res[key]
            shown = ">= line end" if d is None else f"{d:7.1f} mm"
            lines.append(f"  {key}: {shown}   (paper: {paper[key]} mm)")
        if "plot" in res:
            lines.append(f"plot written to {res['plot']}")
        return "\n".join(lines)

    _emit(result, args.json, text)
    return 0


# --- figure -------------------------------------------------------------------------------------


def _cmd_figure(args: argparse.Namespace) -> int:
    from sims.figures import plot_vector_field

    if args.name == "vector-field":
        plot_vector_field(args.out)
    result = {"figure": args.name, "out": str(args.out)}
    _emit(result, args.json, lambda r: f"{r['figure']} written to {r['out']}")
    return 0


# --- bench --------------------------------------------------------------------------------------


def _cmd_bench(args: argparse.Namespace) -> int:
    from sims.bench import run_bench

    result = run_bench(cycles=args.cycles, only=args.only)

    def text(res: dict[str, Any]) -> str:
        return "\n".join(f"{k:>22}: {v}" for k, v in res.items() if k != "machine") + (
            f"\n{'machine':>22}: {res['machine']}"
        )

    _emit(result, args.json, text)
    return 0


# --- build --------------------------------------------------------------------------------------


def _cmd_build(args: argparse.Namespace) -> int:
    from sims.build import build_all

    paths = build_all(Path(args.out))
    result = {"fmus": [str(p) for p in paths]}
    _emit(result, args.json, lambda r: "\n".join(f"built {p}" for p in r["fmus"]))
    return 0


def _parser() -> argparse.ArgumentParser:
    from cdpr.kinematics import KINEMATIC_MODELS

    p = argparse.ArgumentParser(
        prog="cdpr-fcn",
        description="FMI co-simulation components for cable-driven parallel robots (FCN method).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    w = sub.add_parser(
        "workspace",
        help="distance from r0 to the wrench-feasible workspace border along Eq. 21's lines",
        description="For the lines from r0 through r1, r2, r3 (Eq. 21), the distance in mm at "
        "which the wrench-feasible workspace (Eqs. 3, 4) ends, with the platform's weight as the "
        "external wrench.",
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
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_cmd_bench)

    bl = sub.add_parser(
        "build",
        help="build the project's FMUs",
        description="Build every FMU of the project (FMI 2.0 co-simulation).",
    )
    bl.add_argument("--out", default="build/fmus", metavar="DIR")
    bl.add_argument("--json", action="store_true", help="print one JSON object")
    bl.set_defaults(func=_cmd_build)
    _add_run_commands(sub)
    _add_tune_command(sub)
    _add_hil_commands(sub)
    _add_sweep_command(sub)
    return p


# --- run, reproduce -----------------------------------------------------------------------------


def _fmu_dir(path: str) -> Path:
    """The FMU directory, built first if it lacks an FMU of the closed loop."""
    from sims.build import build_all

    fmu_dir = Path(path)
    needed = ("Trajectory.fmu", "FcnController.fmu", "CdprPlant.fmu")
    if not all((fmu_dir / n).is_file() for n in needed):
        print(f"cdpr-fcn: FMUs missing in {fmu_dir}: building them", file=sys.stderr)
        build_all(fmu_dir)
    return fmu_dir


def _settings(args: argparse.Namespace) -> Any:
    from sims.scenarios import Settings

    remote = {
        name: url
        for name, url in (("Plant", args.plant), ("Controller", args.controller_at))
        if url
    }
    for url in remote.values():
        if not url.startswith("socket://"):
            raise ValueError(f"expected socket://HOST:PORT, got {url!r}")
    return Settings(
        fmu_dir=_fmu_dir(args.fmu_dir),
        preset=args.preset,
        progress=None if not args.json else False,
        remote=remote,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from sims import scenarios

    out = Path(args.out) if args.out else None
    if args.experiment == "disturbance":
        summary, _ = scenarios.disturbance(
            args.position, args.controller, _settings(args), out_dir=out
        )
    else:
        summary, _ = scenarios.trajectory(
            args.target, args.speed, args.controller, _settings(args), out_dir=out
        )
    summary = {k: v for k, v in summary.items() if k != "poses"} | (
        {"poses": summary["poses"]} if "poses" in summary else {}
    )

    def text(r: dict[str, Any]) -> str:
        return "\n".join(f"{k:>16}: {v}" for k, v in r.items() if k != "poses")

    _emit(summary, args.json, text)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from sims.report import reproduce

    out = Path(args.out)
    log = (lambda msg: print(msg, file=sys.stderr)) if args.json else print
    summary = reproduce(out, _settings(args), log=log)
    result = {"report": str(out / "report.md"), "reproduce_wall_s": summary["reproduce_wall_s"]}
    _emit(
        result,
        args.json,
        lambda r: f"report written to {r['report']}\nreproduce_wall_s: {r['reproduce_wall_s']:.1f}",
    )
    return 0


def _add_run_commands(sub: Any) -> None:
    """``cdpr-fcn run disturbance|trajectory`` and ``cdpr-fcn reproduce`` (Section 4)."""

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument(
            "--fmu-dir",
            default="build/fmus",
            metavar="DIR",
            help="where the FMUs are (built there if missing)",
        )
        q.add_argument(
            "--preset",
            default="table2",
            help="plant model-error preset (table2: IK drifts as in Table 2; none)",
        )
        q.add_argument(
            "--plant",
            metavar="socket://HOST:PORT",
            help="run the plant at this peer (`cdpr-fcn hil serve`) instead of in-process",
        )
        q.add_argument(
            "--controller-at",
            metavar="socket://HOST:PORT",
            help="run the controller at this peer instead of in-process",
        )
        q.add_argument("--json", action="store_true", help="print one JSON object")

    r = sub.add_parser(
        "run",
        help="run one experiment of Section 4 in the co-simulation",
        description="One experiment of the paper's Section 4, as a co-simulation "
        "of the trajectory, the controller and the plant FMUs at 1 ms.",
    )
    rs = r.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    d = rs.add_parser(
        "disturbance",
        help="place 2.916 kg on the platform and remove it (4.3)",
        description="Hold the pose, settle, place 2.916 kg (ramped), settle, "
        "remove it. Keys: f_mean, f_mean_w, p, p_w, dr_mm, alpha_settle_s.",
    )
    d.add_argument("--position", choices=("r0", "r1", "r2"), required=True)
    d.add_argument("--controller", choices=("ik", "fcn", "mpc"), required=True)
    d.add_argument("--out", metavar="DIR", help="write the run's CSV and JSON summary here")
    common(d)
    d.set_defaults(func=_cmd_run)
    t = rs.add_parser(
        "trajectory",
        help="move from r0 to r1, r2 or r3 (4.4)",
        description="From r0 to the target at peak speed V (0: the static case, "
        "50 poses each measured at a stationary state), then 1 s at rest. Keys: "
        "f_dev_mean, p_mean, p_max, pos_err_max_mm, alpha_settle_s, sim_s, wall_s.",
    )
    t.add_argument("--target", choices=("r1", "r2", "r3"), required=True)
    t.add_argument("--speed", type=float, required=True, metavar="V", help="peak speed, m/s")
    t.add_argument("--controller", choices=("ik", "fcn", "mpc"), required=True)
    t.add_argument("--out", metavar="DIR", help="write the run's CSV and JSON summary here")
    common(t)
    t.set_defaults(func=_cmd_run)

    rp = sub.add_parser(
        "reproduce",
        help="the whole evaluation of Section 4, with report.md",
        description="Disturbance at r0, r1, r2 and the three trajectories at 0, "
        "1/3, 2/3, 1 m/s, for IK and FCN; writes report.md, figures, CSVs.",
    )
    rp.add_argument("--out", default="out/reproduce", metavar="DIR")
    common(rp)
    rp.set_defaults(func=_cmd_reproduce)


def _add_tune_command(sub: Any) -> None:
    """``cdpr-fcn tune``: the PID tuning procedure of Section 3.4 (see sims/tuning.py)."""

    def _cmd_tune(args: argparse.Namespace) -> int:
        from sims.tuning import cli_run, cli_text

        _emit(cli_run(args, log=lambda m: print(m, file=sys.stderr)), args.json, cli_text)
        return 0

    t = sub.add_parser(
        "tune",
        help="tune the FCN's PID from a P-only step experiment (Section 3.4, Eqs. 15-18)",
        description="Step f_ref with a P-only controller (co-simulation, or a recorded CSV), fit "
        "M(s) (2nd/3rd order with dead time), G = M / (K_p (1 - M)) (Eq. 16), and the PID with "
        "gain crossover w_gc and phase margin phi_m (Eqs. 17, 18); the free parameter is fixed "
        "by K_i (default 14.3), K_d, a gain margin or a phase crossover. Margins with "
        "python-control.",
    )
    t.add_argument(
        "--from-csv",
        metavar="FILE",
        help="recorded step: columns time, f_ref, f_mean (or the master's quoted names "
        '"time","Controller.f_ref","Controller.f_mean"); needs --k-p-step',
    )
    t.add_argument("--k-p-step", type=float, metavar="KP", help="K_p of the step experiment")
    t.add_argument(
        "--k-i-step",
        type=float,
        metavar="KI",
        help="identify from a PI loop K_p_step + KI/s instead of P-only (G = M / (R (1 - M)), "
        "Eq. 16 generalized; co-simulated with --k-p-step default 0.01)",
    )
    t.add_argument("--w-gc", type=float, default=17.6, help="gain crossover (rad/s)")
    t.add_argument("--phi-m", type=float, default=80.0, help="phase margin (deg)")
    free = t.add_mutually_exclusive_group()
    free.add_argument("--k-i", type=float, help="integral gain (default 14.3, the paper's)")
    free.add_argument("--k-d", type=float, help="derivative gain instead of K_i")
    free.add_argument("--gain-margin-db", type=float, metavar="X", help="wanted gain margin (dB)")
    free.add_argument("--w-pc", type=float, metavar="X", help="wanted phase crossover (rad/s)")
    t.add_argument(
        "--order",
        choices=("auto", "1", "2", "3"),
        default="auto",
        help="model order (P-only: 2 or 3; PI path: 1 or 2)",
    )
    t.add_argument("--fmu-dir", default="build/fmus", metavar="DIR", help="built FMUs")
    t.add_argument("--f-ref0", type=float, default=15.0, help="f_ref before the step (N)")
    t.add_argument("--f-ref1", type=float, default=20.0, help="f_ref after the step (N)")
    t.add_argument("--t-step", type=float, default=1.0, help="time of the step (s)")
    t.add_argument("--t-end", type=float, default=3.0, help="end of the experiment (s)")
    t.add_argument(
        "--position", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z")
    )
    t.add_argument("--plot", metavar="FILE.png", help="step fit and Bode plot of H = R G")
    t.add_argument(
        "--check",
        action="store_true",
        help="closed-loop step of f_ref with the designed gains in the co-simulation "
        "(overshoot, settling time, steady-state error)",
    )
    t.add_argument("--json", action="store_true", help="print one JSON object")
    t.set_defaults(func=_cmd_tune)


# --- hardware in the loop (sims/hil) -------------------------------------------------------------


def _add_hil_commands(sub: Any) -> None:
    """Register ``build-socket`` and ``hil serve`` (see docs/hil-protocol.md)."""

    def build_socket(args: argparse.Namespace) -> int:
        from sims.build import BuildError
        from sims.hil.build import build_socket_fmu
        from sims.hil.interface import describe_fmu

        try:
            path = build_socket_fmu(Path(args.like), Path(args.out))
        except BuildError as exc:
            raise ValueError(str(exc)) from None
        desc = describe_fmu(args.like)
        result = {
            "fmu": str(path),
            "like": str(args.like),
            "interface_hash": desc["interface_hash"],
            "inputs": sum(v["causality"] == "input" for v in desc["variables"]),
            "outputs": sum(v["causality"] == "output" for v in desc["variables"]),
            "interface_text": desc["interface_text"],
        }
        _emit(
            result,
            args.json,
            lambda r: (
                f"built {r['fmu']} ({r['inputs']} inputs, {r['outputs']} outputs, "
                f"interface hash {r['interface_hash']})"
            ),
        )
        return 0

    def serve(args: argparse.Namespace) -> int:
        import logging

        from sims.hil.server import serve as run_server

        logging.basicConfig(
            level=logging.INFO, stream=sys.stderr, format="%(asctime)s hil serve: %(message)s"
        )
        if not Path(args.fmu).is_file():
            raise FileNotFoundError(f"no FMU {args.fmu}")

        def ready(info: dict[str, Any]) -> None:
            _emit(info, args.json, lambda r: f"serving {r['model']} on {r['url']} ({r['mode']})")
            sys.stdout.flush()

        run_server(args.fmu, args.bind, args.port, args.mode, ready=ready)
        return 0

    bs = sub.add_parser(
        "build-socket",
        help="build a socket FMU mirroring an FMU's variables, computed by a HIL peer",
        description="Build <model>Socket.fmu: same variables as FILE.fmu (names, causality, "
        "units) plus the parameters host, port, mode, timeout_ms, max_misses; each step it "
        "exchanges the inputs and outputs with a CDPR-HIL peer (docs/hil-protocol.md).",
    )
    bs.add_argument("--like", required=True, metavar="FILE.fmu", help="the FMU to mirror")
    bs.add_argument("--out", default="build/fmus", metavar="DIR")
    bs.add_argument("--json", action="store_true", help="print one JSON object")
    bs.set_defaults(func=build_socket)

    h = sub.add_parser(
        "hil",
        help="hardware-in-the-loop peer",
        description="Hardware-in-the-loop exchange over the CDPR-HIL protocol.",
    )
    hsub = h.add_subparsers(dest="hil_command", required=True, metavar="COMMAND")
    hs = hsub.add_parser(
        "serve",
        help="host an FMU behind a socket (one system at a time)",
        description="Serve FILE.fmu to socket FMUs (cdpr-fcn build-socket) until interrupted. "
        "Logs connections to stderr. --port 0 picks a free port (printed).",
    )
    hs.add_argument("--fmu", required=True, metavar="FILE.fmu")
    hs.add_argument("--bind", default="127.0.0.1", metavar="ADDR", help="default: loopback only")
    hs.add_argument("--port", required=True, type=int, metavar="PORT")
    hs.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    hs.add_argument(
        "--json", action="store_true", help="print one JSON object (address, hash) when ready"
    )
    hs.set_defaults(func=serve)


# --- sweeps (sims/sweep.py) ----------------------------------------------------------------------


def _add_sweep_command(sub: Any) -> None:
    """``cdpr-fcn sweep SPEC.toml``: a parameter sweep on Dask (sims/sweep.py, docs/sweeps.md)."""

    def _cmd_sweep(args: argparse.Namespace) -> int:
        from sims.sweep import cli_run, cli_text

        result = cli_run(args, prepare_fmus=_fmu_dir, log=lambda m: print(m, file=sys.stderr))
        _emit(result, args.json, cli_text)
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
    s.add_argument("--out", metavar="DIR", help="default: out/sweeps/<spec name>")
    s.add_argument(
        "--fmu-dir",
        default="build/fmus",
        metavar="DIR",
        help="the FMUs (built there once if missing; workers never build)",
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


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cdpr-fcn``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"] and "--blas-threads" in argv and "numpy" not in sys.modules:
        # BLAS reads its thread count when numpy loads it, i.e. before the parser runs
        i = argv.index("--blas-threads")
        if i + 1 < len(argv) and argv[i + 1].isdigit():
            for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[var] = argv[i + 1]
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"cdpr-fcn {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
