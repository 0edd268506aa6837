"""``cdpr-fcn build``: build every FMU of the project with pythonfmu and make it valid FMI 2.0.

Adding an FMU is one line in :data:`FMUS`. For each entry, :func:`build_fmu`

1. stages the listed pure-Python packages (without ``__pycache__``, and without the slave script
   itself) and passes them to pythonfmu as project files, so they land in the FMU's
   ``resources/`` folder next to the script. pythonfmu puts ``resources/`` first on ``sys.path``
   when it instantiates the slave, so the FMU needs nothing of this project installed; the host's
   Python needs only numpy/scipy (pythonfmu itself is bundled by pythonfmu);
2. runs pythonfmu's ``FmuBuilder.build_FMU`` in a fresh subprocess: the builder imports the script
   as a top-level module and leaves it in ``sys.modules`` and its folder on ``sys.path``, which
   would shadow the bundled copy in a process that later loads the FMU;
3. rewrites ``modelDescription.xml`` in the zip with
   :func:`fmu_common.model_description.fix_model_description` (legal variabilities and initials,
   ModelStructure with InitialUnknowns, UnitDefinitions, naming convention, capability flags), so
   that ``fmpy validate`` reports no problem. The build fails if it still reports one.

Hosts: pythonfmu FMUs share one Python interpreter per process and Python caches modules by name,
so each slave script must have a unique file name; the bundled packages, though, are imported per
build: each FMU runs the code and reads the ``robot.toml`` of its own ``resources/`` folder, also
beside FMUs of other builds (another robot, another version) and beside the host's own copies of
the packages (:mod:`fmu_common.module_sets`; a test loads two builds side by side).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmu_common.model_description import fix_model_description
from sims.cosim.shim import install_shim
from sims.cosim.ssp import SSP_CHECKS

__all__ = [
    "FmuSpec",
    "SSP_FILE",
    "FMUS",
    "PROJECT_ROOT",
    "BuildError",
    "BuiltFile",
    "build_all",
    "build_all_files",
    "build_fmu",
    "sources_fingerprint",
    "is_stale",
]

PROJECT_ROOT = Path(__file__).resolve().parents[2]
# what goes into the FMUs: a build from other versions of these is stale
_FMU_SOURCE_PACKAGES = ("cdpr", "fmu_common", "fcn_fmu", "plant_fmu", "mpc_fmu", "trajectory_fmu")
_FMU_SOURCE_SUFFIXES = (".py", ".c", ".h", ".toml")
FINGERPRINT_FILE = ".sources.sha256"
SSP_FILE = "CdprFcn.ssp"  # the closed loop's SSP archive, in the build directory


def sources_fingerprint() -> str:
    """SHA-256 over the sources the FMUs are built from (their packages' code and data)."""
    import hashlib

    h = hashlib.sha256()
    for pkg in _FMU_SOURCE_PACKAGES:
        for path in sorted((PROJECT_ROOT / pkg).rglob("*")):
            if path.suffix in _FMU_SOURCE_SUFFIXES and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(PROJECT_ROOT)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def is_stale(out_dir: str | Path) -> bool:
    """True if :func:`build_all` wrote ``out_dir`` from other sources than the present ones (its
    stamp differs). A directory without a stamp (FMUs built one by one, or by hand) is not
    judged."""
    stamp = Path(out_dir) / FINGERPRINT_FILE
    return stamp.is_file() and stamp.read_text().strip() != sources_fingerprint()


class BuildError(RuntimeError):
    """An FMU could not be built or does not validate."""


@dataclass(frozen=True)
class FmuSpec:
    """One FMU of the project.

    ``script``: the pythonfmu slave script, relative to the project root; its file name must be
    unique among all FMUs. ``packages``: project folders to bundle into ``resources/`` (relative to
    the project root), normally ``fmu_common``, the FMU's own package and ``cdpr`` if used.
    ``can_get_and_set_state``/``can_serialize_state``: declare FMU state support (true for
    slaves deriving from ``fmu_common.FmuSlave`` whose ``get_internal_state`` is complete and,
    for serialization, picklable). ``can_handle_variable_step``: false for slaves that cannot
    take steps of varying size (``check_sample_time`` still allows any multiple).
    """

    script: str
    packages: tuple[str, ...]
    can_get_and_set_state: bool = True
    can_serialize_state: bool = True
    can_handle_variable_step: bool = True


# The registry: one line per FMU.
FMUS: list[FmuSpec] = [
    FmuSpec("trajectory_fmu/trajectory_fmu_slave.py", ("fmu_common", "cdpr", "trajectory_fmu")),
    FmuSpec("plant_fmu/cdpr_plant_fmu.py", ("fmu_common", "cdpr", "plant_fmu")),
    FmuSpec("fcn_fmu/fcn_controller_fmu.py", ("fmu_common", "cdpr", "fcn_fmu")),
    FmuSpec("mpc_fmu/mpc_controller_fmu.py", ("fmu_common", "cdpr", "mpc_fmu")),
]


@dataclass(frozen=True)
class BuiltFile:
    """A file the build wrote and its validation: ``valid`` None for a file nothing validates
    (an interface sheet); ``checks`` says what validated it, ``problems`` what it found."""

    file: Path
    kind: str  # "fmu", "interface sheet", "ssp"
    valid: bool | None
    checks: str
    problems: tuple[str, ...] = ()


def build_all(out_dir: Path, robot_file: str | Path | None = None) -> list[Path]:
    """Build every FMU in :data:`FMUS` into ``out_dir``, then ``FcnControllerNative.fmu`` (the
    C source-code FMU of :mod:`fcn_fmu.native`, its robot parameters' start values from
    ``robot_file``, default the shipped IPAnema Mini); return the FMU paths in that order.

    Every Python FMU carries the robot file as ``resources/robot.toml`` and is generated for it
    (:func:`build_fmu`); each FMU records the robot (:func:`record_robot`). Also writes, for
    other tools: the loops for the robot ``<out_dir>/CdprFcn.ssd`` and ``CdprMpc.ssd``
    (:func:`sims.cosim.loops.robot_systems`; for the Mini the shipped files), an interface sheet
    ``<out_dir>/<Model>.md`` per FMU (:mod:`sims.cosim.interface_sheet`) and the SSP archive
    ``<out_dir>/CdprFcn.ssp`` (the FCN loop with its FMUs, :mod:`sims.cosim.ssp`). Every file
    written lies under ``out_dir``. :func:`build_all_files` reports every file written with its
    validation.
    """
    return [f.file for f in build_all_files(out_dir, robot_file) if f.kind == "fmu"]


def build_all_files(out_dir: Path, robot_file: str | Path | None = None) -> list[BuiltFile]:
    """:func:`build_all`, returning every file written with its validation result: the FMUs
    (``fmpy validate``; the build fails on a problem), the system structures (kind "ssd"; the
    FCN loop is validated inside the SSP), the interface sheets (not validated) and the SSP
    archive (:func:`sims.cosim.ssp.validate_ssp`)."""
    from cdpr import Robot
    from sims.cosim.interface_sheet import write_interface_sheets
    from sims.cosim.loops import write_systems
    from sims.cosim.ssp import SspError, validate_ssp, write_ssp

    stems = [Path(spec.script).stem for spec in FMUS]
    duplicates = sorted({s for s in stems if stems.count(s) > 1})
    if duplicates:
        raise BuildError(f"slave script names must be unique, duplicated: {duplicates}")
    from fcn_fmu.native import NativeBuildError, build_native_fmu

    try:  # first: a robot file it refuses stops the build at once; validated, or it raises
        native = build_native_fmu(out_dir, robot_file)
    except NativeBuildError as exc:
        raise BuildError(str(exc)) from None
    paths = [build_fmu(spec, out_dir, robot_file=robot_file) for spec in FMUS] + [native]
    names = [p.name for p in paths]
    if len(set(names)) != len(names):
        raise BuildError(f"model identifiers (slave class names) must be unique: {names}")
    # build_fmu refuses an FMU with a problem: what is left passed fmpy validate
    files = [BuiltFile(p, "fmu", True, "fmpy validate") for p in paths]
    out_dir = Path(out_dir).resolve()
    # the loops for this robot (m-sized; the Mini's are the shipped files, byte for byte)
    fcn_ssd, mpc_ssd = write_systems(out_dir, Robot.from_file(_robot_file(robot_file)))
    files += [
        BuiltFile(fcn_ssd, "ssd", None, f"SSP 1.0 system structure, validated in {SSP_FILE}"),
        BuiltFile(mpc_ssd, "ssd", None, "SSP 1.0 system structure, not validated"),
    ]
    files += [
        BuiltFile(p, "interface sheet", None, "Markdown, not validated")
        for p in write_interface_sheets(paths, systems=[fcn_ssd, mpc_ssd])
    ]
    try:
        ssp = write_ssp(fcn_ssd, paths, out_dir / SSP_FILE)
    except SspError as exc:
        raise BuildError(f"cannot write the SSP archive: {exc}") from None
    problems = validate_ssp(ssp)
    files.append(BuiltFile(ssp, "ssp", not problems, SSP_CHECKS, tuple(problems)))
    (out_dir / FINGERPRINT_FILE).write_text(sources_fingerprint() + "\n")
    return files


def build_fmu(
    spec: FmuSpec,
    out_dir: Path,
    root: Path = PROJECT_ROOT,
    robot_file: str | Path | None = None,
) -> Path:
    """Build, fix and validate one FMU into ``out_dir``; return its path.

    ``root`` is the folder ``spec.script`` and ``spec.packages`` are relative to (tests use it to
    build helper slaves that live outside the registry). ``robot_file`` (default: the shipped
    IPAnema Mini) is bundled as ``resources/robot.toml`` (:mod:`fmu_common.built_robot`), and
    pythonfmu's builder runs with ``CDPR_FCN_BUILD_ROBOT`` naming it, so the interface is made
    for that robot. ``fmu_common/module_sets.py`` is bundled as the top-level module
    ``cdpr_fcn_module_sets`` (the slave scripts load their own build's packages with it).
    """
    root = Path(root).resolve()
    script = (root / spec.script).resolve()
    if not script.is_file():
        raise BuildError(f"no slave script {script}")
    robot = _robot_file(robot_file)
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cdpr_fcn_build_") as tmp:
        stage = Path(tmp)
        project_files = [
            str(stage_package(_find_package(p, root), stage, script)) for p in spec.packages
        ]
        project_files += [str(p) for p in stage_runtime_files(stage, robot)]
        fmu = run_pythonfmu(
            script, out_dir, project_files, robot if robot_file is not None else None
        )
    fix_fmu(fmu, spec, robot)
    install_shim(fmu)  # fmi2Error and libpython loading on linux64 (see sims/cosim/shim.py)
    problems = validate(fmu)
    if problems:
        raise BuildError(f"{fmu.name} does not validate:\n" + "\n".join(problems))
    return fmu


def validate(fmu: Path) -> list[str]:
    """The problems ``fmpy validate`` finds in ``fmu`` (empty list: valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(fmu)))


def _find_package(name: str, root: Path) -> Path:
    """``root/name``, else the project's own ``name`` (so helper slaves can bundle fmu_common)."""
    for base in (root, PROJECT_ROOT):
        if (base / name).is_dir():
            return base / name
    raise BuildError(f"package folder {name!r} not found in {root} or {PROJECT_ROOT}")


def _robot_file(robot_file: str | Path | None) -> Path:
    """The robot file a build is for (default: the shipped IPAnema Mini), checked to load."""
    from cdpr import IPANEMA_MINI_FILE, Robot, RobotFileError

    path = Path(robot_file).resolve() if robot_file is not None else IPANEMA_MINI_FILE
    try:
        Robot.from_file(path)
    except RobotFileError as exc:
        raise BuildError(f"robot file: {exc}") from None
    return path


def stage_runtime_files(stage: Path, robot: Path) -> list[Path]:
    """Stage the files every Python FMU carries in ``resources/`` besides its packages: the
    robot file as ``robot.toml`` and ``fmu_common/module_sets.py`` as the top-level module
    ``cdpr_fcn_module_sets.py`` (a folder of its own, so pythonfmu copies the files)."""
    from fmu_common.built_robot import BUILT_ROBOT_FILE
    from fmu_common.module_sets import BUNDLED_NAME

    runtime = stage / "_runtime"
    runtime.mkdir()
    shutil.copyfile(robot, runtime / BUILT_ROBOT_FILE)
    shutil.copyfile(PROJECT_ROOT / "fmu_common" / "module_sets.py", runtime / f"{BUNDLED_NAME}.py")
    return [runtime / BUILT_ROBOT_FILE, runtime / f"{BUNDLED_NAME}.py"]


def stage_package(package: Path, stage: Path, script: Path) -> Path:
    """Copy a package folder into ``stage`` without caches and without the slave script."""
    if not (package / "__init__.py").is_file():
        raise BuildError(f"{package} is not a Python package (no __init__.py)")

    def ignore(folder: str, names: list[str]) -> set[str]:
        skip = {n for n in names if n == "__pycache__" or n.endswith((".pyc", ".pyo"))}
        skip |= {n for n in names if Path(folder, n).resolve() == script}
        return skip

    dest = stage / package.name
    shutil.copytree(package, dest, ignore=ignore)
    return dest


_BUILDER = """
import json, sys
from pythonfmu.builder import FmuBuilder
args = json.loads(sys.argv[1])
path = FmuBuilder.build_FMU(args["script"], dest=args["dest"], project_files=args["files"])
print(json.dumps({"fmu": str(path)}))
"""


def run_pythonfmu(
    script: Path, out_dir: Path, project_files: list[str], robot_file: Path | None = None
) -> Path:
    """Run pythonfmu's builder in a subprocess (see the module docstring for why); with
    ``robot_file``, ``CDPR_FCN_BUILD_ROBOT`` names it there (:mod:`fmu_common.built_robot`),
    without, it is unset (the Mini)."""
    from fmu_common.built_robot import BUILD_ROBOT_ENV

    args = json.dumps({"script": str(script), "dest": str(out_dir), "files": project_files})
    env = dict(os.environ)
    env.pop(BUILD_ROBOT_ENV, None)
    if robot_file is not None:
        env[BUILD_ROBOT_ENV] = str(robot_file)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(PROJECT_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
    )
    proc = subprocess.run(
        [sys.executable, "-c", _BUILDER, args],
        cwd=str(out_dir),
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise BuildError(f"pythonfmu failed to build {script.name}:\n{proc.stderr.strip()}")
    last = proc.stdout.strip().splitlines()[-1]
    return Path(json.loads(last)["fmu"]).resolve()


def fix_fmu(fmu: Path, spec: FmuSpec, robot_file: Path | None = None) -> None:
    """Replace modelDescription.xml in the zip by its fixed version (zips cannot edit in place);
    with ``robot_file``, record the robot it was built for (:func:`record_robot`)."""
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = fix_model_description(
                    data,
                    can_get_and_set_state=spec.can_get_and_set_state,
                    can_serialize_state=spec.can_serialize_state,
                    can_handle_variable_step=spec.can_handle_variable_step,
                )
                if robot_file is not None:
                    data = record_robot(data, robot_file)
            dst.writestr(item, data)
    os.replace(tmp, fmu)


def record_robot(xml: bytes, robot_file: Path) -> bytes:
    """``modelDescription.xml`` recording the robot an FMU was built for, as the native FMU's
    (:mod:`fcn_fmu.native.interface`): ``description`` ends with "built for robot NAME (m = ..
    cables, n = ..; robot file SHA-256 ..)", and ``VendorAnnotations/Tool[@name="cdpr-fcn"]``
    has one ``Robot`` element with the attributes robot_name, robot_sha256, m and n (the FMI 2.0
    schema allows ``Tool`` no other attribute than ``name``). Read it back with
    :func:`fcn_fmu.native.interface.built_for`."""
    import xml.etree.ElementTree as ET

    from cdpr import Robot
    from fcn_fmu.native.interface import robot_record, set_vendor_annotation

    robot = Robot.from_file(robot_file)
    name, sha256 = robot_record(robot)
    root = ET.fromstring(xml)
    described = (root.get("description") or "").split("; built for robot ")[0]
    root.set(
        "description",
        f"{described}; built for robot {name} (m = {robot.m} cables, n = {robot.n}; "
        f"robot file SHA-256 {sha256})",
    )
    set_vendor_annotation(root, robot)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
