"""The HIL interface of an FMU, read from its ``modelDescription.xml`` with fmpy.

Both sides of the protocol derive the interface the same way: the FMU's inputs and outputs of
type Real, Integer, Boolean (Enumeration counts as Integer) in model-description order, a Real's
unit its own or else its declared type's; names and units with whitespace are refused. The socket
FMU also mirrors the parameters (forwarded in the handshake). String inputs or outputs cannot be
carried as float64 and are refused.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from .protocol import Interface, InterfaceVariable
from .socket_fmu_slave import EXTRA_OUTPUTS, EXTRA_PARAMETERS

__all__ = ["InterfaceError", "describe_fmu", "fmu_interface", "fmu_robot", "wire_robot"]

MIRRORED_CAUSALITIES = ("parameter", "input", "output")


class InterfaceError(ValueError):
    """The FMU's variables cannot be carried by the protocol (or clash with the extras)."""


def _kind(v: Any) -> str:
    return "Integer" if v.type == "Enumeration" else v.type


def _start(v: Any, kind: str) -> Any:
    if v.start is None:
        return None
    if kind == "Real":
        return float(v.start)
    if kind == "Integer":
        return int(v.start)
    if kind == "Boolean":
        return str(v.start).strip().lower() in ("true", "1")
    return str(v.start)


def fmu_robot(fmu: str | Path) -> dict[str, Any] | None:
    """The robot an FMU records it was built for (``cdpr-fcn build``:
    ``VendorAnnotations/Tool[@name="cdpr-fcn"]/Robot``, :func:`sims.cosim.build.record_robot`):
    ``{"name", "sha256" (of the robot file), "m", "n"}``, or None for an FMU that records none."""
    from fcn_fmu.native.interface import built_for

    with zipfile.ZipFile(fmu) as z:
        record = built_for(z.read("modelDescription.xml"))
    if not record.get("robot_sha256"):
        return None
    return {
        "name": record.get("robot_name", ""),
        "sha256": record["robot_sha256"],
        "m": int(record["m"]) if record.get("m") else None,
        "n": int(record["n"]) if record.get("n") else None,
    }


def _mini_sha256() -> str:
    from cdpr import ipanema_mini

    return hashlib.sha256(Path(ipanema_mini().source).read_bytes()).hexdigest()


def wire_robot(record: dict[str, Any] | None) -> str | None:
    """The interface's robot token ``"SHA256 NAME"`` (:class:`sims.hil.protocol.Interface`) of a
    robot record (:func:`fmu_robot`): None for no record and for the IPAnema Mini (whose FMUs'
    interface, and hash, are those of a build without robots)."""
    if record is None or record["sha256"] == _mini_sha256():
        return None
    name = "_".join(str(record["name"]).split()) or "-"
    return f"{record['sha256']} {name}"


def describe_fmu(fmu: str | Path) -> dict[str, Any]:
    """The interface description bundled into a socket FMU (``hil_interface.json``).

    ``variables``: the mirrored parameters, inputs and outputs in model-description order with
    name, type, causality, variability, initial, unit, start and description; ``interface_text``
    and ``interface_hash`` (hex): the canonical wire interface (inputs, outputs; the robot the
    FMU was built for if it is not the Mini) and its SHA-256; ``robot``: the FMU's robot record
    (:func:`fmu_robot`, None if it has none) and ``wire_robot`` its interface token.
    """
    fmu = Path(fmu)
    md = read_model_description(str(fmu), validate=False)
    if md.coSimulation is None:
        raise InterfaceError(f"{fmu.name} is not a co-simulation FMU")
    reserved = set(EXTRA_PARAMETERS) | set(EXTRA_OUTPUTS)
    variables = []
    for v in md.modelVariables:
        if v.causality not in MIRRORED_CAUSALITIES:
            continue
        if v.name in reserved:
            raise InterfaceError(
                f"{fmu.name} has a variable named {v.name!r}, which the socket FMU reserves for "
                f"itself ({', '.join(sorted(reserved))})"
            )
        kind = _kind(v)
        if kind == "String" and v.causality != "parameter":
            raise InterfaceError(
                f"{fmu.name}: String {v.causality} {v.name!r} cannot be exchanged per step "
                "(the protocol carries float64 values only)"
            )
        # its own unit, else its declared type's (docs/hil-protocol.md, section 7)
        unit = getattr(v, "unit", None) or (
            v.declaredType.unit if getattr(v, "declaredType", None) is not None else None
        )
        if kind != "Real":
            unit = None
        # the interface text separates its fields by single spaces
        if unit is not None and any(c.isspace() for c in unit):
            raise InterfaceError(
                f"{fmu.name}: unit {unit!r} of {v.name} contains whitespace, which the HIL "
                "interface text cannot carry (docs/hil-protocol.md, section 7)"
            )
        if any(c.isspace() for c in v.name):
            raise InterfaceError(
                f"{fmu.name}: variable name {v.name!r} contains whitespace, which the HIL "
                "interface text cannot carry (docs/hil-protocol.md, section 7)"
            )
        initial = v.initial
        if v.causality == "input":
            initial = None
        variables.append(
            {
                "name": v.name,
                "type": kind,
                "causality": v.causality,
                "variability": v.variability
                or ("continuous" if kind == "Real" and v.causality != "parameter" else None)
                or ("fixed" if v.causality == "parameter" else "discrete"),
                "initial": initial,
                "unit": unit,
                "start": _start(v, kind),
                "description": v.description,
            }
        )
    robot = fmu_robot(fmu)
    token = wire_robot(robot)
    iface = Interface.from_variables(
        [
            InterfaceVariable(v["causality"], v["type"], v["name"], v["unit"])
            for v in variables
            if v["causality"] in ("input", "output")
        ],
        token,
    )
    return {
        "format": "cdpr-hil-socket-description 1",
        "model_name": md.modelName,
        "model_identifier": md.coSimulation.modelIdentifier,
        "guid": md.guid,
        "source_sha256": hashlib.sha256(fmu.read_bytes()).hexdigest(),
        "variables": variables,
        "interface_text": iface.text,
        "interface_hash": iface.hash.hex(),
        "robot": robot,
        "wire_robot": token,
    }


def fmu_interface(fmu: str | Path) -> Interface:
    """The wire interface (inputs, outputs in order) of ``fmu``."""
    desc = describe_fmu(fmu)
    return Interface.from_text(desc["interface_text"])
