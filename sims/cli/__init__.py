"""The ``cdpr-fcn`` command line: one module per command group, each with a ``register(sub)``.

Every subcommand has ``--help``; those that report results take ``--json`` and then print exactly
one JSON object on stdout (diagnostics go to stderr). Library code never sees argparse: the
modules here turn options into calls of :mod:`sims.experiments` and :mod:`sims.cosim`.

Errors. An error the user can cause (a bad option value, an unknown preset, an unreachable
peer, a run the physics ends early, a bad robot file, an FMU error) ends in one line on stderr
that names what is wrong, with exit status 2; ``--verbose`` adds the full log of a failing FMU
(a Python FMU's messages carry its traceback). Anything else is an internal error: exit status 1,
with the traceback only under ``--debug``. ``--debug`` and ``--verbose`` go before or after the
subcommand.

The FMUs' own echo of their errors to stderr (``fmu_common``) is turned off here
(``FMU_COMMON_ECHO_ERRORS=0``, inherited by worker processes): the master reports what they
logged, in the one line.
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile

__all__ = ["main", "user_errors"]

ECHO_ERRORS_ENV = "FMU_COMMON_ECHO_ERRORS"  # read by fmu_common.FmuSlave.fail


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (what is wrong, and where the help is)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def user_errors() -> tuple[type[BaseException], ...]:
    """The exception types that mean "the user's input or environment is wrong" (exit 2)."""
    from cdpr.robot import RobotFileError
    from sims.cosim.build import BuildError
    from sims.cosim.master import MasterError
    from sims.cosim.ssp import SspError

    return (ValueError, OSError, MasterError, RobotFileError, BuildError, SspError)


def _add_global_options(p: argparse.ArgumentParser, default: object) -> None:
    p.add_argument(
        "--debug", action="store_true", default=default, help="show the traceback of an error"
    )
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=default,
        help="after an FMU's error, show everything it logged (tracebacks included)",
    )


def _leaves(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers a command line ends in (those without subcommands)."""
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [p]
    return [leaf for a in subs for q in dict.fromkeys(a.choices.values()) for leaf in _leaves(q)]


def _parser() -> argparse.ArgumentParser:
    from . import bench, build, hil, robot, run, study, sweep, tune, warmup, workspace

    p = _Parser(
        prog="cdpr-fcn",
        description="FMI co-simulation components for cable-driven parallel robots (FCN method).",
    )
    _add_global_options(p, False)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module in (workspace, bench, build, warmup, run, tune, hil, sweep, study, robot):
        module.register(sub)
    for leaf in _leaves(p):
        if leaf is not p:
            # SUPPRESS: not given after the subcommand keeps the value given before it
            _add_global_options(leaf, argparse.SUPPRESS)
            leaf.set_defaults(prog=leaf.prog)
    return p


def _error_line(exc: BaseException) -> str:
    if isinstance(exc, zipfile.BadZipFile):
        return f"not an FMU (not a zip archive): {exc}"
    text = " ".join(str(exc).split()) or type(exc).__name__
    if getattr(exc, "fmu_log", None):
        text += " (--verbose: the FMU's full log)"
    return text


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
    prog = getattr(args, "prog", f"cdpr-fcn {args.command}")
    before = os.environ.get(ECHO_ERRORS_ENV)
    os.environ.setdefault(ECHO_ERRORS_ENV, "0")
    try:
        return _run(args, prog)
    finally:  # main() may be called in-process (tests): leave the environment as it was
        if before is None:
            os.environ.pop(ECHO_ERRORS_ENV, None)


def _run(args: argparse.Namespace, prog: str) -> int:
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        if isinstance(exc, (*user_errors(), zipfile.BadZipFile)):
            print(f"{prog}: error: {_error_line(exc)}", file=sys.stderr)
            if args.verbose:
                for message in getattr(exc, "fmu_log", None) or ():
                    print(message, file=sys.stderr)
            return 2
        print(
            f"{prog}: internal error: {type(exc).__name__}: {' '.join(str(exc).split())} "
            "(rerun with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
