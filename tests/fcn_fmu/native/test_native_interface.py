"""FcnControllerNative.fmu as a file: the interface is FcnController.fmu's, it validates, its
sources compile warning-free as C99 and as C++, fmpy compiles a working binary from the sources
alone, the robot file sets the start values, and interface drift is refused at build time."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fcn_native_harness import motion_inputs, run_algorithm, run_controller_fmu
from fmpy import read_model_description

from cdpr import IPANEMA_MINI_FILE, Robot, ipanema_mini
from cdpr.forces import home_pretension
from fcn_fmu.native import build_native_fmu
from fcn_fmu.native.interface import (
    NativeInterfaceError,
    Variable,
    check_python_interface,
    python_interface,
)
from fcn_fmu.native.package import WARNING_FLAGS, find_compiler, fmi2_include_dir, validate

ATTRIBUTES = ("valueReference", "type", "causality", "variability", "initial", "unit")


def _variables(fmu: Path) -> dict:
    return {v.name: v for v in read_model_description(str(fmu)).modelVariables}


def _start(v) -> object:
    if v.start is None:
        return None
    return float(v.start) if v.type == "Real" else v.start


def test_interface_is_the_python_fmus(native_fmu: Path, python_fmu: Path) -> None:
    """Every variable of the built FcnController.fmu is in the native FMU with the same value
    reference, type, causality, variability, initial, unit and start value; the native FMU's
    own variables (the robot, T_f if Python lacks it) follow with new value references."""
    py, nat = _variables(python_fmu), _variables(native_fmu)
    assert py, "FcnController.fmu has no variables"
    for name, v in py.items():
        assert name in nat, f"{name} missing from the native FMU"
        w = nat[name]
        for attr in ATTRIBUTES:
            assert getattr(w, attr) == getattr(v, attr), (name, attr)
        assert _start(w) == _start(v), name
    extras = [v for name, v in nat.items() if name not in py]
    assert {v.valueReference for v in extras} == set(range(len(py), len(nat)))
    assert all(v.causality == "parameter" and v.variability == "fixed" for v in extras)
    names = {v.name for v in extras}
    assert "T_f" in py or "T_f" in names
    robot = ipanema_mini()
    for i in range(robot.m):
        for j in range(3):
            assert float(nat[f"a[{i + 1},{j + 1}]"].start) == robot.a[i, j]
            assert float(nat[f"b[{i + 1},{j + 1}]"].start) == robot.b[i, j]
            assert float(nat[f"swivel_axis[{i + 1},{j + 1}]"].start) == robot.swivel_axis[i, j]
        assert float(nat[f"pulley_radius[{i + 1}]"].start) == robot.pulley_radius[i]
    md_py, md_nat = (read_model_description(str(p)) for p in (python_fmu, native_fmu))
    assert md_nat.defaultExperiment.stepSize == md_py.defaultExperiment.stepSize
    assert md_nat.coSimulation.modelIdentifier == "FcnControllerNative"
    assert md_nat.coSimulation.canGetAndSetFMUstate
    assert md_nat.coSimulation.canSerializeFMUstate
    assert not md_nat.coSimulation.needsExecutionTool


def test_validates_and_holds_sources_and_binary(native_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    assert list(validate_fmu(str(native_fmu))) == []
    md = read_model_description(str(native_fmu))
    listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    names = set(zipfile.ZipFile(native_fmu).namelist())
    assert listed == ["fcn_fmi2.c"]
    assert {f"sources/{n}" for n in ("fcn_fmi2.c", "fcn_core.c", "fcn_core.h", "config.h")} <= names
    assert "binaries/linux64/FcnControllerNative.so" in names
    assert not any(n.startswith("resources/") for n in names), "needs no Python resources"


@pytest.mark.parametrize(
    "compiler,flags",
    [
        ("cc", ("-std=c99",)),
        ("c++", ("-x", "c++")),
    ],
)
def test_sources_compile_warning_free(
    native_sources: Path, tmp_path: Path, compiler: str, flags: tuple[str, ...]
) -> None:
    """The issue's flags: cc -std=c99 -Wall -Wextra -Wpedantic -Werror, and as C++; also the
    stand-alone fcn_core.c (the core without FMI)."""
    if shutil.which(compiler) is None:
        pytest.skip(f"no {compiler}")
    for source in ("fcn_fmi2.c", "fcn_core.c"):
        for opt in ("-O0", "-O2", "-O3"):
            command = [
                compiler,
                *flags,
                *WARNING_FLAGS,
                "-Werror",
                opt,
                f"-I{native_sources}",
                f"-I{fmi2_include_dir()}",
                "-c",
                str(native_sources / source),
                "-o",
                str(tmp_path / "out.o"),
            ]
            proc = subprocess.run(command, capture_output=True, text=True, check=False)
            assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_only_fmi_functions_exported(native_fmu: Path, tmp_path: Path) -> None:
    if shutil.which("nm") is None:
        pytest.skip("no nm")
    with zipfile.ZipFile(native_fmu) as zf:
        so = Path(zf.extract("binaries/linux64/FcnControllerNative.so", tmp_path))
    proc = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True)
    symbols = [line.split()[-1] for line in proc.stdout.splitlines() if " T " in line]
    assert "fmi2DoStep" in symbols and "fmi2Instantiate" in symbols
    assert [s for s in symbols if not s.startswith("fmi2")] == []


def test_fmpy_compiles_a_working_binary_from_sources(native_fmu: Path, tmp_path: Path) -> None:
    """The built FMU with binaries/ stripped, rebuilt by fmpy.build.build_platform_binary
    (CMake, fmpy's own FMI headers, from the FMU's sources alone); the rebuilt binary runs a
    motion with the Python reference's numbers."""
    if shutil.which("cmake") is None:
        pytest.skip("no cmake (fmpy >= 0.3.26 depends on the cmake package)")
    if find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC)")
    from fmpy import extract
    from fmpy.build import build_platform_binary

    stripped = tmp_path / "stripped.fmu"
    with zipfile.ZipFile(native_fmu) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item.filename))
    assert not any(n.startswith("binaries/") for n in zipfile.ZipFile(stripped).namelist())
    unzip = Path(extract(str(stripped), unzipdir=str(tmp_path / "unzipped")))
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzip, build_dir=tmp_path / "cmake")
    assert (unzip / "binaries" / "linux64" / "FcnControllerNative.so").is_file()
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for path in sorted(unzip.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(unzip).as_posix())
    assert validate(rebuilt) == []
    inputs = motion_inputs(200, 1e-3)
    native = run_controller_fmu(rebuilt, inputs, tmp_path / "run")
    python = run_algorithm(inputs)
    for name, values in python.items():
        assert np.allclose(native[name], values, rtol=0.0, atol=1e-9), name


def test_robot_file_sets_the_start_values(tmp_path: Path) -> None:
    text = IPANEMA_MINI_FILE.read_text()
    text = text.replace("f_ref = 17.5", "f_ref = 18.25").replace("k_c = 28500.0", "k_c = 30000.0")
    text = text.replace("a = [0.5000, -0.3775, 0.447]", "a = [0.5010, -0.3775, 0.447]")
    text = text.replace("cycle_time = 0.001", "cycle_time = 0.002")
    robot_file = tmp_path / "other.toml"
    robot_file.write_text(text)
    fmu = build_native_fmu(tmp_path / "fmu", robot_file=robot_file, compile_binary=False)
    v = _variables(fmu)
    assert float(v["f_ref"].start) == 18.25
    # the forces start as the plant does at home: the IK pretension nearest to the new f_ref
    f_home = home_pretension(Robot.from_file(robot_file))
    assert [float(v[f"f[{i}]"].start) for i in range(1, 9)] == [float(f"{x:.16g}") for x in f_home]
    assert abs(np.mean(f_home) - 18.25) < 1.0
    assert float(v["k_c"].start) == 30000.0
    assert float(v["a[1,1]"].start) == 0.501
    assert float(v["sample_time"].start) == 0.002
    assert read_model_description(str(fmu)).defaultExperiment.stepSize == "0.002"
    assert (
        read_model_description(str(fmu)).guid
        != read_model_description(
            str(build_native_fmu(tmp_path / "default", compile_binary=False))
        ).guid
    )


@pytest.mark.parametrize(("m", "n"), [(3, 3), (6, 6)])
def test_a_robot_without_redundancy_is_refused(m: int, n: int) -> None:
    """FCN needs m > n cables (a nullspace): a planar (n = 3) or spatial (n = 6) robot with
    m <= n stops the build, naming m and n (planar robots with m > 3: test_native_planar)."""
    from fcn_fmu.native.interface import native_interface

    class Robot:
        name = "not redundant"

    Robot.m, Robot.n = m, n
    with pytest.raises(NativeInterfaceError, match=rf"m > n = {n} cables, got m = {m}"):
        native_interface(Robot())  # type: ignore[arg-type]


def test_interface_drift_is_refused() -> None:
    """A variable added to FcnController.fmu that the C code does not implement, or a changed
    causality, stops the build instead of silently producing a different interface."""
    variables = python_interface()
    check_python_interface(variables, 8)  # the current interface is implemented
    new = Variable(
        "K_aw", len(variables), "Real", "parameter", "fixed", "exact", 1.0, 1.0, None, ""
    )
    with pytest.raises(NativeInterfaceError, match="does not implement: K_aw"):
        check_python_interface([*variables, new], 8)
    changed = [
        Variable(v.name, v.vr, v.type, "input", "continuous", None, v.start, v.value, v.unit, "")
        if v.name == "k_c"
        else v
        for v in variables
    ]
    with pytest.raises(NativeInterfaceError, match="k_c is a Real input"):
        check_python_interface(changed, 8)
