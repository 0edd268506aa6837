"""Fixtures of the native FMU's tests: FcnControllerNative.fmu and FcnController.fmu, each built
once per session, the native FMU's sources/ written to a folder, and native FMUs for the test
robots with 7 and 12 cables (robots/*.toml)."""

from __future__ import annotations

from pathlib import Path

import pytest

# TEST_ROBOTS lives in the harness, not here: `from conftest import ...` finds whichever conftest
# module pytest imported first under that name (tests/third_party has one too)
from fcn_native_harness import TEST_ROBOTS


@pytest.fixture(scope="session")
def native_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FcnControllerNative.fmu for the shipped IPAnema Mini, with its linux64 binary."""
    from fcn_fmu.native import build_native_fmu

    return build_native_fmu(tmp_path_factory.mktemp("native_fmu"))


@pytest.fixture(scope="session")
def python_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FcnController.fmu (pythonfmu) built by the project's build pipeline."""
    from sims.cosim.build import FMUS, build_fmu

    spec = next(s for s in FMUS if s.script == "fcn_fmu/fcn_controller_fmu.py")
    return build_fmu(spec, tmp_path_factory.mktemp("python_fmu"))


@pytest.fixture(scope="session")
def native_sources(native_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native FMU's sources/ folder, unpacked."""
    from fcn_fmu.native.bench import extract_sources

    return extract_sources(native_fmu, tmp_path_factory.mktemp("native_sources"))


@pytest.fixture(scope="session")
def robot_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """FcnControllerNative.fmu for each of :data:`TEST_ROBOTS`, with its linux64 binary."""
    from fcn_fmu.native import build_native_fmu

    return {
        key: build_native_fmu(tmp_path_factory.mktemp(f"native_{key}"), robot_file)
        for key, robot_file in TEST_ROBOTS.items()
    }
