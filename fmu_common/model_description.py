"""Make pythonfmu's ``modelDescription.xml`` a valid FMI 2.0 model description.

pythonfmu 0.7.0 writes a model description that ``fmpy validate`` rejects or that is incomplete:

* no ``variability`` attribute unless the slave passes one, so Integer/Boolean/String variables
  default to ``continuous`` (illegal for non-Real types) and parameters too (parameters must be
  ``fixed`` or ``tunable``);
* no ``initial`` attribute unless passed (left to the importer's defaults);
* ``ModelStructure`` has ``Outputs`` but no ``InitialUnknowns`` (the project's slaves add them,
  with their dependencies, in :meth:`fmu_common.FmuSlave.to_xml`; they are kept);
* no ``UnitDefinitions`` for the units our Real variables carry;
* ``variableNamingConvention="structured"`` always, and the capability flags as given at build.

:func:`fix_model_description` repairs these on the XML text, so it works on any pythonfmu FMU. It
fills in *missing* attributes from the FMI 2.0 defaults and raises :class:`ModelDescriptionError`
on combinations that are explicitly illegal (an author error that must not be guessed away).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = [
    "ModelDescriptionError",
    "fix_model_description",
    "initial_dependencies",
    "LEGAL_COMBINATIONS",
]


class ModelDescriptionError(ValueError):
    """The model description has an explicit, illegal causality/variability/initial."""


# FMI 2.0 spec, section 2.2.7, table of allowed (causality, variability, initial). None: the
# attribute must be absent (inputs and independent). The first initial listed per pair is the
# default we write when the attribute is missing.
LEGAL_COMBINATIONS: dict[tuple[str, str], tuple[str | None, ...]] = {
    ("parameter", "fixed"): ("exact",),
    ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): (None,),
    ("input", "continuous"): (None,),
    ("output", "constant"): ("exact",),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",),
    ("local", "fixed"): ("calculated", "approx"),
    ("local", "tunable"): ("calculated", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
    ("independent", "continuous"): (None,),
}

_TYPE_TAGS = ("Real", "Integer", "Boolean", "String", "Enumeration")

# Base-unit exponents (kg, m, s, A, K, mol, cd, rad) of units we use; others get a bare <Unit>.
_BASE_UNITS: dict[str, dict[str, str]] = {
    "m": {"m": "1"},
    "s": {"s": "1"},
    "kg": {"kg": "1"},
    "rad": {"rad": "1"},
    "N": {"kg": "1", "m": "1", "s": "-2"},
    "N.m": {"kg": "1", "m": "2", "s": "-2"},
    "m/s": {"m": "1", "s": "-1"},
    "m/s2": {"m": "1", "s": "-2"},
    "rad/s": {"rad": "1", "s": "-1"},
    "rad/s2": {"rad": "1", "s": "-2"},
    "kg.m2": {"kg": "1", "m": "2"},
    "N/m": {"kg": "1", "s": "-2"},
    "N.s/m": {"kg": "1", "s": "-1"},
}


def _default_variability(causality: str, type_tag: str) -> str:
    if causality in ("parameter", "calculatedParameter"):
        return "fixed"
    return "continuous" if type_tag == "Real" else "discrete"


def _declared_dependencies(root: ET.Element) -> dict[int, list[int]]:
    """``{index: [known indices]}`` of the InitialUnknowns that carry a dependencies attribute."""
    declared: dict[int, list[int]] = {}
    for unknown in root.findall("ModelStructure/InitialUnknowns/Unknown"):
        text = unknown.get("dependencies")
        if text is None:
            continue
        try:
            declared[int(unknown.get("index", ""))] = [int(t) for t in text.split()]
        except ValueError:
            raise ModelDescriptionError(
                f"InitialUnknowns: unreadable Unknown index={unknown.get('index')!r} "
                f"dependencies={text!r}"
            ) from None
    return declared


def initial_dependencies(xml: bytes) -> dict[str, list[str]]:
    """The InitialUnknowns of a model description by name: ``{unknown: [known names]}``; an
    unknown without a dependencies attribute (depends on every known) is left out."""
    root = ET.fromstring(xml)
    names = [sv.get("name", "") for sv in root.findall("ModelVariables/ScalarVariable")]
    return {
        names[index - 1]: [names[i - 1] for i in deps]
        for index, deps in _declared_dependencies(root).items()
    }


def fix_model_description(
    xml: bytes,
    *,
    can_get_and_set_state: bool,
    can_serialize_state: bool,
    can_handle_variable_step: bool = True,
) -> bytes:
    """Return a corrected copy of the model description ``xml`` (see the module docstring)."""
    root = ET.fromstring(xml)
    if root.get("fmiVersion") != "2.0":
        raise ModelDescriptionError(
            f"expected an FMI 2.0 model description, got {root.get('fmiVersion')}"
        )
    variables = root.find("ModelVariables")
    if variables is None:
        raise ModelDescriptionError("no ModelVariables element")

    declared = _declared_dependencies(root)
    outputs: list[int] = []
    initial_unknowns: list[int] = []
    knowns: set[int] = set()
    units: list[str] = []
    structured = False
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name", "")
        structured |= "[" in name or "." in name
        type_node = next((c for c in sv if c.tag in _TYPE_TAGS), None)
        if type_node is None:
            raise ModelDescriptionError(f"variable {name!r} has no type element")
        causality = sv.get("causality", "local")
        variability = sv.get("variability") or _default_variability(causality, type_node.tag)
        if type_node.tag != "Real" and variability == "continuous":
            raise ModelDescriptionError(
                f"variable {name!r} of type {type_node.tag} cannot be continuous; use discrete"
            )
        allowed = LEGAL_COMBINATIONS.get((causality, variability))
        if allowed is None:
            raise ModelDescriptionError(
                f"variable {name!r}: causality={causality!r} with variability={variability!r} "
                "is not allowed by FMI 2.0"
            )
        initial = sv.get("initial") or allowed[0]
        if initial not in allowed:
            raise ModelDescriptionError(
                f"variable {name!r}: initial={initial!r} is not allowed for causality="
                f"{causality!r}, variability={variability!r} (allowed: {allowed})"
            )
        sv.set("causality", causality)
        sv.set("variability", variability)
        if initial is None:
            sv.attrib.pop("initial", None)
        else:
            sv.set("initial", initial)
        if initial == "calculated":
            type_node.attrib.pop("start", None)  # FMI 2.0: calculated variables have no start
        elif type_node.get("start") is None:
            raise ModelDescriptionError(f"variable {name!r} needs a start value")
        unit = type_node.get("unit") if type_node.tag == "Real" else None
        if unit and unit not in units:
            units.append(unit)
        if causality == "input" or (causality == "parameter" and initial == "exact"):
            knowns.add(index)
        if causality == "output":
            outputs.append(index)
            if initial in ("approx", "calculated"):
                initial_unknowns.append(index)
        elif causality == "calculatedParameter":
            initial_unknowns.append(index)

    # ModelStructure: rebuilt from scratch, with the dependencies the slave declared for its
    # initial unknowns. Without a "dependencies" attribute an unknown depends on all knowns,
    # which is always correct (if conservative).
    for index, deps in declared.items():
        if index not in initial_unknowns:
            raise ModelDescriptionError(
                f"InitialUnknowns: variable {index} has declared dependencies but is not an "
                "initial unknown (an output or calculated parameter with initial calculated/approx)"
            )
        bad = [i for i in deps if i not in knowns]
        if bad:
            raise ModelDescriptionError(
                f"InitialUnknowns: variable {index} depends on {bad}, which are not inputs or "
                "exact parameters"
            )
    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    structure = ET.SubElement(root, "ModelStructure")
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for i in outputs:
            ET.SubElement(node, "Unknown", index=str(i))
    if initial_unknowns:
        node = ET.SubElement(structure, "InitialUnknowns")
        for i in initial_unknowns:
            unknown = ET.SubElement(node, "Unknown", index=str(i))
            if i in declared:
                unknown.set("dependencies", " ".join(str(d) for d in declared[i]))

    # UnitDefinitions go right after the CoSimulation element (schema order).
    old_units = root.find("UnitDefinitions")
    if old_units is not None:
        root.remove(old_units)
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise ModelDescriptionError("no CoSimulation element")
    if units:
        unit_defs = ET.Element("UnitDefinitions")
        for unit in units:
            u = ET.SubElement(unit_defs, "Unit", name=unit)
            if unit in _BASE_UNITS:
                ET.SubElement(u, "BaseUnit", _BASE_UNITS[unit])
        root.insert(list(root).index(cosim) + 1, unit_defs)

    cosim.set("canGetAndSetFMUstate", str(bool(can_get_and_set_state)).lower())
    cosim.set(
        "canSerializeFMUstate", str(bool(can_serialize_state and can_get_and_set_state)).lower()
    )
    cosim.set("canHandleVariableCommunicationStepSize", str(bool(can_handle_variable_step)).lower())
    root.set("variableNamingConvention", "structured" if structured else "flat")

    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
