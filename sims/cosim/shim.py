"""Put the project's FMI 2.0 shim in front of pythonfmu's Linux binary in an FMU.

Why: pythonfmu 0.7.0's binary can only return ``fmi2Discard`` (``do_step`` returned False) or
``fmi2Fatal`` (a Python exception escaped); it cannot return ``fmi2Error``. And it does not link
libpython: it needs the Py* symbols already in the process, which a C host does not have. The shim
(``sims/cosim/fmi2_shim/fmi2_shim.c``, our own small C library) fixes both without touching
pythonfmu:

* :func:`install_shim` renames ``binaries/linux64/<id>.so`` to
  ``binaries/linux64/<id>_pythonfmu.so``, puts the shim in its place and writes
  ``resources/cdpr_fcn_shim.cfg``. The shim exports the same
  34 ``fmi2*`` functions as pythonfmu's binary (the co-simulation API and the common functions;
  pythonfmu exports no model-exchange functions) and forwards each call to the original, which it
  ``dlopen``\\ s from its own folder (``dladdr``). The host's callback structure, and so the FMI
  logger, is passed through unchanged.
* The FMI 2.0 co-simulation state machine per instance (see the C file, point 1, and
  docs/using-the-fmus.md 1.4): a call out of its state, or a setter of a variable not settable
  in the state, is ``fmi2Error`` with one log line; after any ``fmi2Error`` only getters,
  ``fmi2Terminate``, ``fmi2Reset``, ``fmi2FreeInstance`` and the FMU-state functions are
  accepted, and every refusal names the first error. For the setter checks
  :func:`install_shim` writes one ``var=`` line per variable (type, value reference, causality,
  variability, effective initial, name) from the FMU's final ``modelDescription.xml``. Errors
  reach the host's logger whatever ``loggingOn`` says.
* Status mapping, driven by the slave's local Integer ``_error_code`` (see
  :mod:`fmu_common.slave`; its value reference is written into the configuration):
  ``fmi2DoStep`` returning ``fmi2Discard`` becomes ``fmi2Error`` when the code is 1 (error state)
  and stays ``fmi2Discard`` for 2 (:class:`fmu_common.StepRejected`); setters,
  ``fmi2Enter/ExitInitializationMode``, ``fmi2Reset`` and ``fmi2SetFMUstate`` return ``fmi2Error``
  when the code is 1 after an otherwise successful call (the glue caught an exception there, or
  the instance is still in its error state). An FMU without ``_error_code`` keeps pythonfmu's
  statuses, except for the next point.
* ``fmi2Fatal`` (a Python exception escaped the glue, e.g. a getter called with an unknown value
  reference, a failing ``get_internal_state`` or serialization, an exception in the slave's
  constructor during ``fmi2Reset``): pythonfmu 0.7.0 then releases the instance's Python objects
  but keeps dangling pointers to them, so any further call -- its ``fmi2Reset`` and
  ``fmi2FreeInstance`` included -- uses or releases freed memory (seen as random crashes later).
  The shim returns ``fmi2Error`` for that call, refuses every later call on the instance with
  ``fmi2Error`` (logged) without forwarding it, and ``fmi2FreeInstance`` frees only the shim's
  part: the broken pythonfmu instance is leaked, the process and the other instances go on.
* Release before ``fmi2FreeInstance`` and ``fmi2Reset``: the shim writes -1 into ``_error_code``
  (:data:`fmu_common.slave.RELEASE_REQUEST`), on which the glue calls the slave's ``release()``
  (a socket FMU closes its connection). pythonfmu's Python object is in reference cycles, so
  without this it would close only at Python's next cyclic garbage collection.
* pythonfmu 0.7.0 also double-frees its interpreter state at process exit (an abort in C hosts);
  the shim releases that state from an ``atexit`` handler first (see the C file).
* libpython for non-Python hosts: see "C hosts" below.

The shim binary is compiled at build time with ``$CC`` or ``cc`` when available (the compile is
warning-free with ``-Wall -Wextra``); otherwise the prebuilt
``sims/cosim/fmi2_shim/linux64/fmi2_shim.so``
committed with the source is used (a machine with only Python and pip). Rebuild the prebuilt after
changing the source with ``make -C sims/cosim/fmi2_shim`` (or ``python -m sims.cosim.shim
--rebuild``), which
also records the source's SHA-256 next to it (a test checks that it is up to date). The
prebuilt was built with gcc 12 on glibc 2.36 and needs glibc >= 2.34 (the ``dl*`` symbols moved into
libc then); pythonfmu's own binary needs glibc >= 2.32.

Windows: the ``binaries/win64`` DLL of pythonfmu is left as it is (no shim there), so on Windows
errors stay ``fmi2Discard``/``fmi2Fatal`` as described in :mod:`fmu_common.slave`.

C hosts (facts for the user guide; checked on this machine with pyenv CPython 3.11.7):

* pythonfmu's binary starts (``Py_Initialize``) an embedded interpreter if the process has none,
  and imports the slave from ``resources/`` plus whatever the slave imports (numpy, scipy): these
  must be installed for THAT Python. The FMU bundles the project's packages and pythonfmu itself.
* The shim loads libpython with ``RTLD_NOW | RTLD_GLOBAL`` before the original when
  ``Py_IsInitialized`` is not yet in the process. It tries, in order: ``$CDPR_FCN_LIBPYTHON``,
  ``$PYTHONFMU_LIBPYTHON``, the ``libpython`` path recorded by the build (the building Python's
  ``sysconfig`` ``LIBDIR/INSTSONAME``, here
  ``/root/.pyenv/versions/3.11.7/lib/libpython3.11.so.1.0``) and the bare soname
  (``libpython3.11.so.1.0``, found through ``LD_LIBRARY_PATH``/ldconfig). If
  none loads, ``fmi2Instantiate`` logs the list through the FMI logger and returns NULL.
* The building Python must have a SHARED libpython (``sysconfig.get_config_var("Py_ENABLE_SHARED")
  == 1``; pyenv builds are static unless ``PYTHON_CONFIGURE_OPTS=--enable-shared``; distribution
  and python.org builds are shared). With a static Python the build records no path and a C host
  must set ``CDPR_FCN_LIBPYTHON`` to some shared libpython of the same minor version (numpy etc.
  installed for it) -- or itself link/dlopen libpython globally before loading the FMU.
* pythonfmu 0.7.0 calls a bare ``Py_Initialize`` (no program name, no home), so the embedded
  interpreter takes its prefix -- the standard library -- from the first ``python3`` on the
  host's ``PATH``: with ``PATH=/usr/bin:/bin`` here the pyenv libpython ran Debian's
  ``/usr/lib/python3.11`` and did not find numpy. A C host must therefore set
  ``PYTHONHOME`` to the prefix of that libpython's installation (``sys.base_prefix`` of the
  building Python, recorded as ``python_home`` in the configuration). The interpreter does not
  see a virtual environment either: set ``PYTHONPATH`` to its site-packages (recorded as
  ``python_site``) when numpy/scipy are installed there. Both keys are informational; the shim
  does not read them.
* Recipe verified by hand on this machine (a 60-line C host: dlopen the extracted
  ``binaries/linux64/<id>.so`` with ``RTLD_NOW | RTLD_LOCAL``, dlsym, ``fmi2Instantiate`` with
  the ``file://`` URI of ``resources/``, steps, a failing step -> 3, free, instantiate again,
  exit 0)::

      cc -o host host.c -ldl        # the host links neither libpython nor anything else
      env -i PATH=/usr/bin:/bin \
          PYTHONHOME=/root/.pyenv/versions/3.11.7 \
          PYTHONPATH=/tmp/venv/lib/python3.11/site-packages \
          ./host <dir>/binaries/linux64/GlueProbe.so file://<dir>/resources <guid>

  (``CDPR_FCN_LIBPYTHON=/path/libpython3.11.so.1.0`` only if the recorded path does not exist.)
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from functools import lru_cache
from pathlib import Path

from fmu_common.slave import ERROR_CODE_VARIABLE

__all__ = [
    "CONFIG_NAME",
    "PREBUILT_SHIM",
    "SHIM_SOURCE",
    "ShimError",
    "compile_shim",
    "install_shim",
    "libpython",
    "shim_binary",
    "source_hash",
]

SHIM_DIR = Path(__file__).resolve().parent / "fmi2_shim"
SHIM_SOURCE = SHIM_DIR / "fmi2_shim.c"
PREBUILT_SHIM = SHIM_DIR / "linux64" / "fmi2_shim.so"
PREBUILT_SOURCE_HASH = SHIM_DIR / "linux64" / "fmi2_shim.c.sha256"  # source of the prebuilt
CONFIG_NAME = "cdpr_fcn_shim.cfg"  # in resources/; the name is fixed in fmi2_shim.c
ORIGINAL_SUFFIX = "_pythonfmu.so"
CFLAGS = ("-O2", "-Wall", "-Wextra", "-fPIC", "-shared")
LIBS = ("-ldl",)  # part of libc since glibc 2.34; harmless there


class ShimError(RuntimeError):
    """The shim cannot be compiled or installed into an FMU."""


def source_hash() -> str:
    """SHA-256 (hex) of :data:`SHIM_SOURCE`; the prebuilt records the hash it was built from."""
    return hashlib.sha256(SHIM_SOURCE.read_bytes()).hexdigest()


def compile_shim(out: Path, cc: str | None = None) -> Path:
    """Compile :data:`SHIM_SOURCE` into the shared library ``out`` with ``cc``; return ``out``.

    ``cc`` defaults to ``$CC``, else ``cc`` on the PATH. Warnings are errors here: the source is
    meant to be warning-free with ``-Wall -Wextra``.
    """
    cc = cc or os.environ.get("CC") or shutil.which("cc")
    if not cc:
        raise ShimError("no C compiler (set CC or install cc)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *CFLAGS, "-Werror", "-o", str(out), str(SHIM_SOURCE), *LIBS]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise ShimError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")
    return out


@lru_cache(maxsize=1)
def shim_binary() -> bytes:
    """The shim library: compiled from source if a C compiler exists, else the prebuilt one."""
    if os.environ.get("CC") or shutil.which("cc"):
        with tempfile.TemporaryDirectory(prefix="cdpr_fcn_shim_") as tmp:
            try:
                return compile_shim(Path(tmp) / "fmi2_shim.so").read_bytes()
            except ShimError as exc:
                warnings.warn(f"using the prebuilt FMI shim: {exc}", stacklevel=2)
    if not PREBUILT_SHIM.is_file():
        raise ShimError(f"no C compiler and no prebuilt shim {PREBUILT_SHIM}")
    return PREBUILT_SHIM.read_bytes()


def libpython() -> tuple[str, str]:
    """(absolute path, soname) of this Python's shared libpython; ("", soname) if it has none.

    The path is recorded for C hosts; it is empty when this Python is statically linked (then a
    host must name a libpython in ``CDPR_FCN_LIBPYTHON``).
    """
    version = (
        sysconfig.get_config_var("LDVERSION") or f"{sys.version_info[0]}.{sys.version_info[1]}"
    )
    soname = sysconfig.get_config_var("INSTSONAME") or f"libpython{version}.so.1.0"
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not soname.endswith((".so", ".so.1.0")):
        return "", f"libpython{version}.so.1.0"
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    path = Path(libdir, soname)
    return (str(path) if path.is_file() else ""), soname


# FMI 2.0 section 2.2.7: the type letters of the configuration and the default ``initial``
_TYPE_LETTERS = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B", "String": "S"}


def _default_initial(causality: str, variability: str) -> str:
    """FMI 2.0's default ``initial`` of a variable without the attribute ("none": not allowed)."""
    if causality in ("input", "independent"):
        return "none"
    if causality == "parameter" or variability == "constant":
        return "exact"
    return "calculated"  # calculatedParameter, output, local


def _variables(root: ET.Element) -> list[tuple[str, int, str, str, str, str]]:
    """(type letter, value reference, causality, variability, effective initial, name) of every
    scalar variable, for the shim's setter checks (see fmi2_shim.c, point 1)."""
    out = []
    for sv in root.iter("ScalarVariable"):
        kind = next((c.tag for c in sv if c.tag in _TYPE_LETTERS), None)
        if kind is None:
            raise ShimError(f"variable {sv.get('name')!r} has no type element")
        causality = sv.get("causality", "local")
        variability = sv.get("variability", "continuous")
        initial = sv.get("initial") or _default_initial(causality, variability)
        name = sv.get("name", "")
        if "\n" in name or "\r" in name:
            raise ShimError(f"variable name {name!r} contains a line break")
        out.append(
            (
                _TYPE_LETTERS[kind],
                int(sv.get("valueReference")),
                causality,
                variability,
                initial,
                name,
            )
        )
    return out


def _model_info(xml: bytes) -> tuple[str, int | None, list[tuple[str, int, str, str, str, str]]]:
    """(co-simulation modelIdentifier, value reference of ``_error_code`` or None, variables)."""
    root = ET.fromstring(xml)
    cosim = root.find("CoSimulation")
    if cosim is None or not cosim.get("modelIdentifier"):
        raise ShimError("the model description has no CoSimulation modelIdentifier")
    vr = None
    for sv in root.iter("ScalarVariable"):
        if sv.get("name") == ERROR_CODE_VARIABLE and sv.find("Integer") is not None:
            vr = int(sv.get("valueReference"))
    return cosim.get("modelIdentifier"), vr, _variables(root)


def _config(
    original: str,
    error_vr: int | None,
    variables: list[tuple[str, int, str, str, str, str]] = (),
) -> bytes:
    """The text of ``resources/cdpr_fcn_shim.cfg`` (read by fmi2_shim.c: key=value lines)."""
    path, soname = libpython()
    lines = [
        "# FMI shim configuration (sims/cosim/shim.py); keys read by fmi2_shim/fmi2_shim.c",
        f"original={original}",
        f"error_code_vr={'' if error_vr is None else error_vr}",
        f"libpython={path}",
        f"libpython_soname={soname}",
        f"python_version={sys.version_info[0]}.{sys.version_info[1]}",
        "# informational for C hosts (PYTHONHOME, PYTHONPATH); not read by the shim",
        f"python_home={sys.base_prefix}",
        f"python_site={sysconfig.get_paths()['purelib']}",
        "# the state machine's setter checks: var=<R|I|B|S> <vr> <causality> <variability> "
        "<initial> <name>",
        *(f"var={t} {vr} {c} {v} {i} {n}" for t, vr, c, v, i, n in variables),
    ]
    return ("\n".join(lines) + "\n").encode()


def install_shim(fmu_path: Path) -> None:
    """Rewrite the FMU zip ``fmu_path`` so that the shim fronts pythonfmu's linux64 binary.

    Renames ``binaries/linux64/<id>.so`` to ``<id>_pythonfmu.so``, adds the shim as
    ``binaries/linux64/<id>.so`` and writes ``resources/cdpr_fcn_shim.cfg``. Installing twice
    replaces the shim and the configuration and keeps the original. ``binaries/win64`` is not
    touched. Raises :class:`ShimError` if the FMU has no linux64 binary.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as src:
        names = src.namelist()
        identifier, error_vr, variables = _model_info(src.read("modelDescription.xml"))
        binary = f"binaries/linux64/{identifier}.so"
        original = f"binaries/linux64/{identifier}{ORIGINAL_SUFFIX}"
        config = f"resources/{CONFIG_NAME}"
        if binary not in names:
            raise ShimError(f"{fmu_path.name} has no {binary}")
        already = original in names
        shim = shim_binary()
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                if item.filename in (binary, config) or (already and item.filename == original):
                    continue
                dst.writestr(item, src.read(item.filename))
            kept = src.getinfo(original if already else binary)
            renamed = zipfile.ZipInfo(original, date_time=kept.date_time)
            renamed.external_attr = kept.external_attr or (0o755 << 16)
            dst.writestr(renamed, src.read(kept.filename), zipfile.ZIP_DEFLATED)
            info = zipfile.ZipInfo(binary, date_time=kept.date_time)
            info.external_attr = 0o755 << 16
            dst.writestr(info, shim, zipfile.ZIP_DEFLATED)
            text = _config(Path(original).name, error_vr, variables)
            dst.writestr(
                zipfile.ZipInfo(config, date_time=kept.date_time), text, zipfile.ZIP_DEFLATED
            )
    tmp = fmu_path.with_suffix(".fmu.shim.tmp")
    tmp.write_bytes(buffer.getvalue())
    os.replace(tmp, fmu_path)


def _main(argv: list[str]) -> int:
    """``python -m sims.cosim.shim --rebuild``: recompile the committed prebuilt shim; or
    install."""
    if argv == ["--rebuild"]:
        print(compile_shim(PREBUILT_SHIM))
        PREBUILT_SOURCE_HASH.write_text(source_hash() + "\n")
        return 0
    if argv and not argv[0].startswith("-"):
        for fmu in argv:
            install_shim(Path(fmu))
        return 0
    print("usage: python -m sims.cosim.shim --rebuild | FMU...", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
