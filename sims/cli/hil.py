"""``cdpr-fcn build-socket`` and ``cdpr-fcn hil serve``: hardware-in-the-loop
(docs/hil-protocol.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import check_fmu_file, emit, robot_fmus


def robot_component_fmu(
    robot_file: str | None,
    component: str | None,
    fmu: str | None,
    fmu_dir: str | None,
    option: str = "--fmu",
) -> tuple[Path, Path | None, Any]:
    """The FMU of ``--fmu``/``--like`` FILE, or of ``--component NAME`` in the loop of
    ``--robot FILE`` (its build directory, built first if needed; ``--fmu-dir`` another one):
    (that FMU, the build directory or None, the robot or None).

    With both ``--robot`` and a named FMU, the FMU must record that robot (refused in one line
    otherwise). Raises ValueError naming the option."""
    from sims.cosim.loops import FCN_LOOP_SSD
    from sims.cosim.master import read_ssd
    from sims.experiments.scenarios import robot_system
    from sims.hil.interface import fmu_robot

    from .common import robot_from

    if fmu is not None and component is not None:
        raise ValueError(f"give {option} FILE.fmu or --component NAME, not both")
    if fmu is not None:
        check_fmu_file(fmu, option)
        if robot_file is not None:
            robot = robot_from(robot_file)
            import hashlib

            sha = hashlib.sha256(Path(robot.source).read_bytes()).hexdigest()
            record = fmu_robot(fmu)
            if record is None or record["sha256"] != sha:
                built = "no robot" if record is None else f"robot {record['name']!r}"
                raise ValueError(
                    f"{fmu} was built for {built}, not for {robot.name!r} ({robot_file}): "
                    f"use --robot {robot_file} --component NAME, or an FMU of its build"
                )
            return Path(fmu), None, robot
        return Path(fmu), None, None
    if component is None:
        raise ValueError(f"give {option} FILE.fmu, or --component NAME (and --robot FILE)")
    # every robot's loop has the components of the shipped one: checked before any build
    names = sorted(c.name for c in read_ssd(FCN_LOOP_SSD).components)
    if component not in names:
        raise ValueError(f"--component {component!r}: the loop has {', '.join(names)}")
    robot, directory = robot_fmus(robot_file, fmu_dir)
    ssd = robot_system(robot, directory) if robot_file is not None else FCN_LOOP_SSD
    components = {c.name: c.source for c in read_ssd(ssd).components}
    if component not in components:
        raise ValueError(f"--component {component!r}: the loop has {', '.join(sorted(components))}")
    return directory / components[component], directory, robot if robot_file else None


def _cmd_build_socket(args: argparse.Namespace) -> int:
    from sims.cosim.build import BuildError
    from sims.hil.build import build_socket_fmu
    from sims.hil.interface import describe_fmu

    like, directory, robot = robot_component_fmu(
        args.robot, args.component, args.like, args.fmu_dir, "--like"
    )
    out = Path(args.out) if args.out else (directory or Path("build/fmus"))
    try:
        path = build_socket_fmu(like, out)
    except BuildError as exc:
        raise ValueError(str(exc)) from None
    desc = describe_fmu(like)
    result = {
        "fmu": str(path),
        "like": str(like),
        "interface_hash": desc["interface_hash"],
        "inputs": sum(v["causality"] == "input" for v in desc["variables"]),
        "outputs": sum(v["causality"] == "output" for v in desc["variables"]),
        "interface_text": desc["interface_text"],
    }
    if desc.get("robot") is not None:
        result["robot"] = desc["robot"]
    emit(
        result,
        args.json,
        lambda r: (
            f"built {r['fmu']} ({r['inputs']} inputs, {r['outputs']} outputs, "
            f"interface hash {r['interface_hash']}"
            + (f"; robot {r['robot']['name']}, m = {r['robot']['m']})" if "robot" in r else ")")
        ),
    )
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from sims.hil.server import serve as run_server

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s hil serve: %(message)s",
    )
    fmu, _, robot = robot_component_fmu(args.robot, args.component, args.fmu, args.fmu_dir)

    def ready(info: dict[str, Any]) -> None:
        if robot is not None:
            info = {**info, "robot": robot.name, "m": int(robot.m)}
        on = f" for {robot.name} (m = {robot.m})" if robot is not None else ""
        emit(info, args.json, lambda r: f"serving {r['model']}{on} on {r['url']} ({r['mode']})")
        sys.stdout.flush()

    run_server(
        fmu,
        args.bind,
        args.port,
        args.mode,
        ready=ready,
        drop_rate=args.drop_rate,
        delay_rate=args.delay_rate,
        delay_s=args.delay_s,
        seed=args.loss_seed,
    )
    return 0


def _robot_options(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--robot",
        metavar="FILE",
        help=f"robot TOML file: {what} the FMU of --component built for it (its build "
        "directory build/fmus-<sha8>, built first if needed); with FILE.fmu, check that the "
        "FMU was built for it",
    )
    p.add_argument(
        "--component",
        metavar="NAME",
        help="a component of the robot's FCN/IK loop: Plant, Controller or Trajectory "
        "(default robot: the IPAnema Mini's build/fmus)",
    )
    p.add_argument(
        "--fmu-dir",
        metavar="DIR",
        help="with --component: the build directory (default build/fmus, another robot "
        "build/fmus-<sha8>)",
    )


def register(sub: Any) -> None:
    """Register ``build-socket`` and ``hil serve`` (see docs/hil-protocol.md)."""
    bs = sub.add_parser(
        "build-socket",
        help="build a socket FMU mirroring an FMU's variables, computed by a HIL peer",
        description="Build <model>Socket.fmu: same variables as FILE.fmu (names, causality, "
        "units) plus the parameters host, port, mode, timeout_ms, max_misses; each step it "
        "exchanges the inputs and outputs with a CDPR-HIL peer (docs/hil-protocol.md).",
    )
    bs.add_argument("--like", metavar="FILE.fmu", help="the FMU to mirror")
    _robot_options(bs, "mirror")
    bs.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="default: the FMUs' build directory (--component), else build/fmus",
    )
    bs.add_argument("--json", action="store_true", help="print one JSON object")
    bs.set_defaults(func=_cmd_build_socket)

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
    hs.add_argument("--fmu", metavar="FILE.fmu", help="the FMU to serve")
    _robot_options(hs, "serve")
    hs.add_argument("--bind", default="127.0.0.1", metavar="ADDR", help="default: loopback only")
    hs.add_argument("--port", required=True, type=int, metavar="PORT")
    hs.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    hs.add_argument(
        "--json", action="store_true", help="print one JSON object (address, hash) when ready"
    )
    lossy = hs.add_argument_group("lossy mode (a bad link, for tests; docs/hil-protocol.md)")
    lossy.add_argument(
        "--drop-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="drop each REPLY with probability P (0..1; default 0)",
    )
    lossy.add_argument(
        "--delay-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="else send it --delay-s late with probability P (default 0)",
    )
    lossy.add_argument(
        "--delay-s", type=float, default=0.0, metavar="S", help="the delay, s (default 0)"
    )
    lossy.add_argument(
        "--loss-seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the drop/delay decisions (default 0)",
    )
    hs.set_defaults(func=_cmd_serve)
