"""Interface sheets: one short Markdown page per FMU, generated from its modelDescription.xml.

``cdpr-fcn build`` writes ``<out>/<Model>.md`` next to each ``<Model>.fmu``
(:func:`write_interface_sheets`). A sheet is what an engineer needs to wire the FMU into their
own tool without opening the zip: the FMU's identity (model identifier, GUID, FMI type,
platforms), the default experiment (the 1 ms communication step), the capability flags, the
Python runtime the pythonfmu binary needs, the connections the project's own system files make
to it, and every model variable with its value reference, type, unit, causality, variability,
initial, start value and description, grouped as inputs, outputs, parameters and others.
Everything but the runtime note and the connections comes from the model description itself,
including the robot the FMU was built for (name, m, n, SHA-256 of the robot file; the
``VendorAnnotations`` the build records).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from fcn_fmu.native.interface import built_for

__all__ = ["interface_sheet", "write_interface_sheets", "SECTIONS"]

# (title, causalities) in sheet order; every causality of FMI 2.0 lands in one section
SECTIONS: list[tuple[str, tuple[str, ...]]] = [
    ("Inputs", ("input",)),
    ("Outputs", ("output",)),
    ("Parameters", ("parameter", "calculatedParameter", "structuralParameter")),
    ("Other variables", ("local", "independent")),
]
_SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_GUIDE = "docs/using-the-fmus.md"


def _cell(value: Any) -> str:
    """A Markdown table cell: '-' for nothing, pipes escaped, one line."""
    if value is None or value == "":
        return "-"
    return str(value).replace("|", "\\|").replace("\n", " ")


def _unit(v: Any) -> str:
    """The variable's unit, or its declared type's."""
    unit = getattr(v, "unit", None)
    if not unit and v.declaredType is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit or ""


def _start(v: Any) -> str:
    if v.start is None:
        return ""
    if v.type == "String":
        return f'"{v.start}"'
    return str(v.start)


def _runtime(zf: zipfile.ZipFile) -> dict[str, str]:
    """The shim configuration's keys (python_version, libpython, ...), if the FMU has one."""
    try:
        text = zf.read("resources/cdpr_fcn_shim.cfg").decode()
    except KeyError:
        return {}
    pairs = (line.split("=", 1) for line in text.splitlines() if "=" in line)
    return {k.strip(): v.strip() for k, v in pairs if not k.startswith("#")}


def _source_files(zf: zipfile.ZipFile) -> list[str]:
    """The compilation units a source-code FMU lists in ``<CoSimulation><SourceFiles>``."""
    root = ET.fromstring(zf.read("modelDescription.xml"))
    return [f.get("name", "") for f in root.findall("CoSimulation/SourceFiles/File")]


def _system_connections(fmu_name: str, systems: Iterable[Path]) -> list[str]:
    """Markdown: in which shipped .ssd this FMU is which component, and what is wired to it."""
    lines = []
    for ssd in systems:
        try:
            root = ET.parse(ssd).getroot()
        except (OSError, ET.ParseError):
            continue
        names = [
            c.get("name")
            for c in root.iter(f"{{{_SSD_NS}}}Component")
            if Path(c.get("source", "")).name == fmu_name
        ]
        for name in names:
            rows = []
            for c in root.iter(f"{{{_SSD_NS}}}Connection"):
                se, sc = c.get("startElement"), c.get("startConnector")
                ee, ec = c.get("endElement"), c.get("endConnector")
                if ee == name:
                    rows.append(f"| `{ec}` | from | `{se}.{sc}` |")
                if se == name:
                    rows.append(f"| `{sc}` | to | `{ee}.{ec}` |")
            lines += ["", f"`{ssd.name}`, component `{name}`:", ""]
            lines += ["| variable | | connected |", "| --- | --- | --- |", *rows]
    return lines


def interface_sheet(fmu: str | Path, systems: Iterable[str | Path] | None = None) -> str:
    """The Markdown interface sheet of ``fmu``.

    ``systems``: ``.ssd`` files whose connections to this FMU are listed (default: the shipped
    :data:`sims.cosim.loops.FCN_LOOP_SSD` and, if present, ``MPC_LOOP_SSD``).
    """
    from fmpy import read_model_description

    fmu = Path(fmu)
    md = read_model_description(str(fmu), validate=False)
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        runtime = _runtime(zf)
        sources = _source_files(zf)
        robot = built_for(zf.read("modelDescription.xml"))
    platforms = sorted(
        {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
    )
    cs = md.coSimulation
    kinds = [k for k, it in (("Co-Simulation", cs), ("Model Exchange", md.modelExchange)) if it]
    lines = [
        f"# {md.modelName} -- interface sheet",
        "",
        f"Generated from `modelDescription.xml` of `{fmu.name}` by `cdpr-fcn build`. How to use",
        f"the FMU in FMPy, a C host, OMSimulator, Simulink, Dymola or TwinCAT: `{_GUIDE}`.",
        "",
        f"{md.description or ''}".strip(),
        "",
        "| | |",
        "| --- | --- |",
        f"| FMI version | {md.fmiVersion} ({', '.join(kinds) or 'none'}) |",
        f"| model identifier | `{cs.modelIdentifier if cs else '-'}` |",
        f"| GUID | `{md.guid}` |",
        f"| generation tool | {_cell(md.generationTool)} |",
        f"| platforms | {', '.join(platforms) or '-'} |",
    ]
    if robot:
        lines.append(
            f"| built for robot | {_cell(robot.get('robot_name'))} (m = {_cell(robot.get('m'))}"
            f" cables, n = {_cell(robot.get('n'))}; robot file SHA-256 "
            f"`{_cell(robot.get('robot_sha256'))}`) |"
        )
    de = md.defaultExperiment
    if de is not None:
        lines.append(
            f"| default experiment | start {_cell(de.startTime)} s, stop {_cell(de.stopTime)} s, "
            f"step {_cell(de.stepSize)} s |"
        )
    if cs is not None:
        flags = [
            "needsExecutionTool",
            "canHandleVariableCommunicationStepSize",
            "canInterpolateInputs",
            "canBeInstantiatedOnlyOncePerProcess",
            "canGetAndSetFMUstate",
            "canSerializeFMUstate",
        ]
        lines.append(
            "| capabilities | "
            + ", ".join(f"{f}={str(bool(getattr(cs, f, False))).lower()}" for f in flags)
            + " |"
        )
    if runtime:
        lines.append(
            f"| runtime | pythonfmu: CPython {runtime.get('python_version', '?')} with numpy "
            "and scipy; on linux64 the FMI shim loads "
            f"`{runtime.get('libpython_soname', 'libpython')}` (see the guide) |"
        )
    if sources:
        lines.append(
            "| source code | `sources/`, compilation units "
            + ", ".join(f"`{s}`" for s in sources)
            + " (C, FMI 2.0 headers from the importer); no runtime needed |"
        )
    lines.append(f"| variables | {len(md.modelVariables)} |")
    if systems is None:
        from sims.cosim.loops import FCN_LOOP_SSD, SYSTEMS_DIR

        systems = [FCN_LOOP_SSD, SYSTEMS_DIR / "CdprMpc.ssd"]
    wired = _system_connections(fmu.name, [Path(s) for s in systems if Path(s).is_file()])
    if wired:
        lines += ["", "## In the project's systems", *wired]
    header = "| name | vr | type | unit | causality | variability | initial | start | description |"
    for title, causalities in SECTIONS:
        rows = [v for v in md.modelVariables if v.causality in causalities]
        if not rows:
            continue
        lines += ["", f"## {title} ({len(rows)})", "", header, "|" + " --- |" * 9]
        for v in rows:
            lines.append(
                "| "
                + " | ".join(
                    [
                        f"`{v.name}`",
                        str(v.valueReference),
                        v.type,
                        _cell(_unit(v)),
                        v.causality,
                        _cell(v.variability),
                        _cell(v.initial),
                        _cell(_start(v)),
                        _cell(v.description),
                    ]
                )
                + " |"
            )
    return "\n".join(lines) + "\n"


def write_interface_sheets(
    fmus: Iterable[str | Path],
    out_dir: str | Path | None = None,
    systems: Iterable[str | Path] | None = None,
) -> list[Path]:
    """Write ``<Model>.md`` for each FMU (next to it, or into ``out_dir``); return the paths.
    ``systems``: as for :func:`interface_sheet` (the build passes the loops it wrote)."""
    systems = list(systems) if systems is not None else None
    written = []
    for fmu in fmus:
        fmu = Path(fmu)
        target = (Path(out_dir) if out_dir is not None else fmu.parent) / f"{fmu.stem}.md"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(interface_sheet(fmu, systems))
        written.append(target)
    return written
