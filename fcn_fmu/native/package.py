"""Package ``FcnControllerNative.fmu``: the FCN controller as a C99 source-code FMI 2.0 FMU.

:func:`build_native_fmu` is the one entry point (``cdpr-fcn build`` is to call it). The FMU
holds

* ``modelDescription.xml`` (:mod:`fcn_fmu.native.interface`: FcnController.fmu's variables and
  value references, then T_f if the Python interface lacks it, then the robot parameters), with
  ``<SourceFiles>`` under ``<CoSimulation>``;
* ``sources/``: fcn_fmi2.c (the only compilation unit; it includes fcn_core.c), fcn_core.c,
  fcn_core.h and the generated config.h and variables.h. The FMI 2.0 headers are not shipped:
  importers bring their own, as for the Modelica Association's Reference FMUs;
* ``binaries/linux64/FcnControllerNative.so`` when built on Linux x86-64 with a C compiler
  (``$CC``, else ``cc``, ``gcc`` or ``clang``); other hosts compile the sources (fmpy's
  ``build_platform_binary`` does it with CMake).

The FMU is validated with fmpy before it is returned.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

from cdpr.robot import Robot, load_robot

from .interface import (
    MODEL_IDENTIFIER,
    config_header,
    guid_of,
    model_description,
    native_interface,
    variables_header,
)

__all__ = [
    "NativeBuildError",
    "SOURCE_DIR",
    "STATIC_SOURCES",
    "C_FLAGS",
    "WARNING_FLAGS",
    "build_native_fmu",
    "write_sources",
    "find_compiler",
    "fmi2_include_dir",
    "compile_shared_library",
    "compile_driver",
    "DRIVER_SOURCE",
    "platform_folder",
    "validate",
]

SOURCE_DIR = Path(__file__).resolve().parent / "src"
"""The hand-written C sources (the generated headers are written next to copies of them)."""

STATIC_SOURCES = ("fcn_core.h", "fcn_core.c", "fcn_fmi2.c")

DRIVER_SOURCE = Path(__file__).resolve().parent / "tools" / "fcn_driver.c"
"""A C host that includes the FMU's sources: timing (``time N``) and, under valgrind, every
FMI call and bad-input case (``exercise N``); see its header comment."""

WARNING_FLAGS = ("-Wall", "-Wextra", "-Wpedantic")
"""The warnings the sources are kept free of (tests add -Werror, in C99 and in C++)."""

# -ffp-contract=off: no fused multiply-add, so that a cycle gives the Python reference's numbers
# on targets with FMA (aarch64; x86-64 has none at the baseline ISA anyway). -O3: its loop
# vectorization (baseline SSE2) keeps IEEE semantics, since without -ffast-math no sum is
# reordered (the native == Python tests hold bit for bit); measured on the 12-cable cycle
# (fcn_driver "time", best of 5, AMD EPYC): 2.20 us at -O2, 1.63 us at -O3 (the Mini: 1.09, 1.05).
OPTIMIZE = "-O3"
C_FLAGS = ("-std=c99", OPTIMIZE, "-fPIC", "-ffp-contract=off", "-fvisibility=hidden")


class NativeBuildError(RuntimeError):
    """The native FMU could not be generated, compiled or validated."""


def fmi2_include_dir() -> Path:
    """The FMI 2.0 headers fmpy ships (fmi2Functions.h, ...), for compiling here."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else the first of cc, gcc, clang on PATH, else None."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"]) or os.environ["CC"]
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def platform_folder() -> str | None:
    """The FMI 2.0 binaries folder of this host if the packager can build for it, else None."""
    if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
        return "linux64"
    return None


def write_sources(folder: Path, robot: Robot | None = None) -> bytes:
    """Write the FMU's sources/ files for ``robot`` (default: the shipped IPAnema Mini) into
    ``folder``; return the matching modelDescription.xml."""
    robot = load_robot(None) if robot is None else robot
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    variables = native_interface(robot)
    digest = hashlib.sha256()
    for name in STATIC_SOURCES:
        digest.update((SOURCE_DIR / name).read_bytes())
    digest.update(variables_header(variables).encode())
    xml = model_description(robot, variables, digest.hexdigest())
    for name in STATIC_SOURCES:
        shutil.copyfile(SOURCE_DIR / name, folder / name)
    (folder / "config.h").write_text(config_header(robot, variables, guid_of(xml)))
    (folder / "variables.h").write_text(variables_header(variables))
    return xml


def compile_shared_library(
    sources: Path,
    output: Path,
    *,
    compiler: str | None = None,
    extra_flags: tuple[str, ...] = (),
) -> str:
    """Compile the FMU's ``sources`` folder into the shared library ``output``.

    Returns the compiler's diagnostics (empty when warning-free). Raises NativeBuildError if
    there is no compiler or the compilation fails.
    """
    compiler = compiler or find_compiler()
    if compiler is None:
        raise NativeBuildError("no C compiler found (set CC, or install cc/gcc/clang)")
    sources = Path(sources)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    command = [
        compiler,
        *C_FLAGS,
        *WARNING_FLAGS,
        *extra_flags,
        "-shared",
        f"-I{sources}",
        f"-I{fmi2_include_dir()}",
        "-o",
        str(output),
        str(sources / "fcn_fmi2.c"),
        "-lm",
    ]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise NativeBuildError(
            f"compiling {output.name} failed:\n{' '.join(command)}\n{proc.stderr.strip()}"
        )
    return proc.stderr.strip()


def compile_driver(
    sources: Path,
    output: Path,
    *,
    optimize: str = OPTIMIZE,
    debug: bool = False,
    compiler: str | None = None,
) -> Path:
    """Compile :data:`DRIVER_SOURCE` against an FMU's ``sources`` folder into ``output``."""
    compiler = compiler or find_compiler()
    if compiler is None:
        raise NativeBuildError("no C compiler found (set CC, or install cc/gcc/clang)")
    output = Path(output)
    command = [
        compiler,
        "-std=c99",
        optimize,
        "-ffp-contract=off",
        *(["-g"] if debug else []),
        *WARNING_FLAGS,
        "-D_POSIX_C_SOURCE=200809L",
        f"-I{sources}",
        f"-I{fmi2_include_dir()}",
        "-o",
        str(output),
        str(DRIVER_SOURCE),
        "-lm",
    ]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling the driver failed:\n{' '.join(command)}\n{proc.stderr}")
    return output


def build_native_fmu(
    out_dir: str | Path,
    robot_file: str | Path | None = None,
    compile_binary: bool = True,
) -> Path:
    """Write ``<out_dir>/FcnControllerNative.fmu`` and return its path.

    Parameters
    ----------
    out_dir : folder for the FMU (created if missing).
    robot_file : robot TOML file (docs/robot-file.md) whose geometry, force limits, k_c, f_ref
        and cycle time become the start values; None: the shipped IPAnema Mini. Any robot with
        m > n cables, spatial (n = 6) or planar (n = 3; the pose x_des[1..6] stays spatial with
        z, a, b locked at 0): the interface (f[1..m], l_cmd[1..m], alpha/beta[1..m-n]) and the C
        code's FCN_M, FCN_N and FCN_DOF_ROWS are sized from it, and the modelDescription
        records the robot's name and the SHA-256 of the file (description,
        VendorAnnotations/Tool "cdpr-fcn").
    compile_binary : also build binaries/linux64/FcnControllerNative.so where that is possible
        (Linux x86-64 with a C compiler; a warning otherwise). False: a source-only FMU.

    Returns
    -------
    The path of the FMU. Raises NativeBuildError (or RobotFileError for a bad robot file) if it
    cannot be generated, compiled or validated.
    """
    robot = load_robot(robot_file)
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / f"{MODEL_IDENTIFIER}.fmu"
    with tempfile.TemporaryDirectory(prefix="fcn_native_") as tmp:
        stage = Path(tmp) / "fmu"
        try:
            xml = write_sources(stage / "sources", robot)
        except ValueError as exc:
            raise NativeBuildError(f"cannot generate {fmu.name}: {exc}") from None
        (stage / "modelDescription.xml").write_bytes(xml)
        if compile_binary:
            folder = platform_folder()
            if folder is None or find_compiler() is None:
                warnings.warn(
                    f"{fmu.name}: no binary built (needs Linux x86-64 and a C compiler); the FMU "
                    "holds sources only",
                    stacklevel=2,
                )
            else:
                diagnostics = compile_shared_library(
                    stage / "sources", stage / "binaries" / folder / f"{MODEL_IDENTIFIER}.so"
                )
                if diagnostics:
                    warnings.warn(f"{fmu.name}: compiler warnings:\n{diagnostics}", stacklevel=2)
        tmp_fmu = fmu.with_suffix(".fmu.tmp")
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(stage.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(stage).as_posix())
        os.replace(tmp_fmu, fmu)
    problems = validate(fmu)
    if problems:
        raise NativeBuildError(f"{fmu.name} does not validate:\n" + "\n".join(problems))
    return fmu


def validate(fmu: Path) -> list[str]:
    """The problems ``fmpy validate`` finds in ``fmu`` (empty: valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(fmu)))
