"""Import of CASPR robot models (the open MATLAB CDPR toolbox) into a robot file.

CASPR describes a robot in two XML files (``data/model_config/models/SCDM/...`` in CASPR): a
``*_bodies.xml`` with the links (mass, centre of mass, inertia, joint type and initial pose) and a
``*_cables.xml`` with named cable sets, each cable with its force limits and attachment points.
:func:`caspr_to_toml` turns a single-body model with ideal cables into the text of a robot file
(``docs/robot-file.md``); what CASPR does not carry (cable stiffness and damping, winches,
drives, f_ref, the controller cycle) gets the defaults of :func:`scaled_defaults`, each marked
``# DEFAULT`` in the written file. ``docs/caspr-import.md`` lists what maps to what.

Read (CASPR's semantics, from its sources ``src/Model/...``):

- ``<link_rigid>``: exactly one (link 1); its ``<joint type>`` one of :data:`JOINT_TYPES`;
  ``q_initial`` becomes ``home.pose`` (a quaternion converted to Cardan XYZ angles, which are
  CASPR's SPATIAL_EULER_XYZ convention R = R_x R_y R_z too); ``<parent><location>`` (the
  joint's origin in the base frame) is added to the home position.
- ``<physical>``: ``mass``; ``com_location`` (in the joint frame) -> ``platform.center_of_mass``;
  ``inertia`` about the centre of mass (``ref="com"``; ``ref="joint"`` is moved to the centre of
  mass by the parallel-axis theorem, as CASPR does).
- ``<cable_ideal>``: ``force_min``/``force_max`` (equal for all cables: the robot file has one
  range), one attachment on link 0 (``cable.a``, base frame) and one on link 1 (``cable.b``, in
  the joint frame; with ``attachment_reference="com"`` CASPR gives it relative to the centre of
  mass, so com_location is added).
- gravity: CASPR's fixed 9.81 m/s^2 along -z of the base frame.

Refused, with one line naming the element (:class:`CasprImportError`): several links, a joint
type not in :data:`JOINT_TYPES`, a cable type other than ``cable_ideal``, a cable with more or
fewer than two attachments or one on another link than 0 and 1, cables with different force
limits, an unknown cable set, malformed numbers.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .pose import cardan_angles

__all__ = [
    "CasprImportError",
    "CasprModel",
    "JOINT_TYPES",
    "read_caspr",
    "caspr_to_toml",
    "scaled_defaults",
    "MINI_F_MAX",
    "default_points",
]

JOINT_TYPES = ("SPATIAL", "SPATIAL_EULER_XYZ", "SPATIAL_QUATERNION", "PLANAR_XY")
"""Joint types the importer reads. SPATIAL (not a joint type of the present CASPR) is read by
the number of its q_initial values: 6 as SPATIAL_EULER_XYZ, 7 as SPATIAL_QUATERNION."""

CASPR_GRAVITY = 9.81
"""CASPR's SystemModel.GRAVITY_CONSTANT, m/s^2, along -z of the base frame."""

MINI_F_MAX = 25.0
"""f_max of the IPAnema Mini (paper, Section 4), N: the reference of :func:`scaled_defaults`."""


class CasprImportError(ValueError):
    """A CASPR model the importer cannot read or represent; the message names the element."""


@dataclass(frozen=True)
class CasprModel:
    """What the importer read from a CASPR model (SI units, CASPR's base frame).

    name : the link's name. joint : its joint type. motion : "spatial" or "planar".
    home : (n,) initial pose [x, y, z, a, b, c] or [x, y, theta], parent location included.
    mass, center_of_mass (3,), inertia (3, 3) about the centre of mass, in the joint frame.
    a : (m, 3) base anchors; b : (m, 3) platform anchors in the joint frame.
    cable_names : (m,) CASPR's cable names. f_min, f_max : force limits, N.
    cable_set : the cable set read. bodies, cables : the files read.
    """

    name: str
    joint: str
    motion: str
    home: np.ndarray
    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    a: np.ndarray
    b: np.ndarray
    cable_names: tuple[str, ...]
    f_min: float
    f_max: float
    cable_set: str
    bodies: str
    cables: str


def _parse(path: str | Path, what: str) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise CasprImportError(f"CASPR {what} file not found: {path}") from None
    except ET.ParseError as exc:
        raise CasprImportError(f"{path}: not valid XML: {exc}") from None


def _vector(text: str | None, where: str, size: int | None = None) -> np.ndarray:
    try:
        v = np.array([float(t) for t in (text or "").split()], dtype=float)
    except ValueError:
        raise CasprImportError(f"{where}: not a list of numbers: {text!r}") from None
    if size is not None and v.shape != (size,):
        raise CasprImportError(f"{where}: needs {size} numbers, got {v.size}: {text!r}")
    if not np.all(np.isfinite(v)):
        raise CasprImportError(f"{where}: numbers must be finite: {text!r}")
    return v


def _child(elem: ET.Element, tag: str, where: str) -> ET.Element:
    found = elem.find(tag)
    if found is None:
        raise CasprImportError(f"{where}: missing <{tag}>")
    return found


def _number(elem: ET.Element, tag: str, where: str) -> float:
    return float(_vector(_child(elem, tag, where).text, f"{where} <{tag}>", 1)[0])


def _quaternion_to_angles(q: np.ndarray, where: str) -> np.ndarray:
    """Cardan XYZ angles of CASPR's quaternion (q0 real; Quaternion.ToRotationMatrix)."""
    norm = float(np.linalg.norm(q))
    if norm < 1e-12:
        raise CasprImportError(f"{where}: the quaternion of q_initial is zero")
    q0, q1, q2, q3 = q / norm
    R = np.array(
        [
            [1 - 2 * (q2**2 + q3**2), 2 * q1 * q2 - 2 * q0 * q3, 2 * q0 * q2 + 2 * q1 * q3],
            [2 * q1 * q2 + 2 * q0 * q3, 1 - 2 * (q1**2 + q3**2), -2 * q0 * q1 + 2 * q2 * q3],
            [-2 * q0 * q2 + 2 * q1 * q3, 2 * q0 * q1 + 2 * q2 * q3, 1 - 2 * (q1**2 + q2**2)],
        ]
    )
    return cardan_angles(R)


def _read_bodies(path: str | Path) -> dict:
    root = _parse(path, "bodies")
    if root.tag != "bodies_system":
        raise CasprImportError(f"{path}: root element <{root.tag}> is not <bodies_system>")
    links = _child(root, "links", f"{path}")
    items = list(links)
    rigid = [e for e in items if e.tag == "link_rigid"]
    others = [e for e in items if e.tag != "link_rigid"]
    if others:
        raise CasprImportError(
            f"{path}: <{others[0].tag}> in <links>: only one <link_rigid> can be imported"
        )
    if len(rigid) != 1:
        raise CasprImportError(
            f"{path}: <links> has {len(rigid)} <link_rigid> elements: only a single-body model "
            "(one link) can be imported"
        )
    link = rigid[0]
    num = link.get("num", "1")
    where = f'{path}: <link_rigid num="{num}">'
    if num.strip() != "1":
        raise CasprImportError(f'{where}: the single link must have num="1"')
    joint = _child(link, "joint", where)
    jtype = (joint.get("type") or "").strip()
    if jtype not in JOINT_TYPES:
        raise CasprImportError(
            f'{where} <joint type="{jtype}">: joint type not supported (supported: '
            f"{', '.join(JOINT_TYPES)})"
        )
    q = _vector(joint.get("q_initial"), f"{where} <joint q_initial>")
    if jtype == "SPATIAL":
        jtype = {6: "SPATIAL_EULER_XYZ", 7: "SPATIAL_QUATERNION"}.get(q.size, jtype)
    sizes = {"SPATIAL_EULER_XYZ": 6, "SPATIAL_QUATERNION": 7, "PLANAR_XY": 3, "SPATIAL": 6}
    if q.size != sizes[jtype]:
        raise CasprImportError(
            f"{where} <joint q_initial>: joint type {jtype} needs {sizes[jtype]} values, "
            f"got {q.size}"
        )
    parent = link.find("parent")
    offset = np.zeros(3)
    if parent is not None:
        pnum = parent.findtext("num", "0").strip()
        if pnum != "0":
            raise CasprImportError(f"{where} <parent><num>{pnum}</num>: the parent must be 0")
        loc = parent.find("location")
        if loc is not None:
            offset = _vector(loc.text, f"{where} <parent><location>", 3)
    physical = _child(link, "physical", where)
    mass = _number(physical, "mass", f"{where} <physical>")
    com = _vector(
        _child(physical, "com_location", f"{where} <physical>").text,
        f"{where} <com_location>",
        3,
    )
    inertia_el = _child(physical, "inertia", f"{where} <physical>")
    iw = f"{where} <inertia>"
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = (
        _number(inertia_el, k, iw) for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
    )
    inertia = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    ref = (inertia_el.get("ref") or "").strip()
    if ref == "joint":  # CASPR's BodyModelRigid: I_G = I_O - m (r.r I - r r^T)
        inertia = inertia - mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
    elif ref != "com":
        raise CasprImportError(f'{iw}: ref="{ref}" is neither "com" nor "joint"')
    if jtype == "PLANAR_XY":
        motion = "planar"
        home = np.array([q[0] + offset[0], q[1] + offset[1], q[2]])
    else:
        motion = "spatial"
        angles = q[3:6] if jtype == "SPATIAL_EULER_XYZ" else _quaternion_to_angles(q[3:], where)
        home = np.concatenate([q[:3] + offset, angles])
    return {
        "name": (link.get("name") or Path(path).stem).strip(),
        "joint": jtype,
        "motion": motion,
        "home": home,
        "mass": mass,
        "com": com,
        "inertia": inertia,
        "offset": offset,
    }


def _read_cables(path: str | Path, cable_set: str | None, com: np.ndarray) -> dict:
    root = _parse(path, "cables")
    if root.tag != "cables":
        raise CasprImportError(f"{path}: root element <{root.tag}> is not <cables>")
    sets = {s.get("id"): s for s in root.findall("cable_set")}
    wanted = cable_set or root.get("default_cable_set") or next(iter(sets), None)
    if wanted not in sets:
        raise CasprImportError(
            f'{path}: no <cable_set id="{wanted}"> (there are: {", ".join(map(str, sets))})'
        )
    a, b, names, limits = [], [], [], []
    for k, cable in enumerate(sets[wanted]):
        name = cable.get("name") or f"#{k + 1}"
        where = f'{path}: <{cable.tag} name="{name}"> in cable set "{wanted}"'
        if cable.tag != "cable_ideal":
            raise CasprImportError(f"{where}: only <cable_ideal> cables can be imported")
        ref = (cable.get("attachment_reference") or "").strip()
        if ref not in ("joint", "com"):
            raise CasprImportError(
                f'{where}: attachment_reference="{ref}" is neither "joint" nor "com"'
            )
        props = _child(cable, "properties", where)
        limits.append(
            (
                _number(props, "force_min", f"{where} <properties>"),
                _number(props, "force_max", f"{where} <properties>"),
            )
        )
        attachments = _child(cable, "attachments", where).findall("attachment")
        if len(attachments) != 2:
            raise CasprImportError(
                f"{where}: has {len(attachments)} <attachment> elements: only a cable from the "
                "base (link 0) straight to the platform (link 1) can be imported"
            )
        at: dict[int, np.ndarray] = {}
        for att in attachments:
            link_text = _child(att, "link", where).text
            try:
                link = int((link_text or "").strip())
            except ValueError:
                raise CasprImportError(f"{where} <link>: not an integer: {link_text!r}") from None
            if link not in (0, 1):
                raise CasprImportError(
                    f"{where} <attachment><link>{link}</link>: attachments on other links than "
                    "the base (0) and the platform (1) cannot be imported"
                )
            if link in at:
                raise CasprImportError(
                    f"{where}: both attachments are on link {link}: a cable must run from the "
                    "base (0) to the platform (1)"
                )
            at[link] = _vector(
                _child(att, "location", where).text, f"{where} <location> (link {link})", 3
            )
        a.append(at[0])
        b.append(at[1] + com if ref == "com" else at[1])
        names.append(name)
    if not a:
        raise CasprImportError(f'{path}: <cable_set id="{wanted}"> has no cables')
    for name, lim in zip(names[1:], limits[1:], strict=True):
        if lim != limits[0]:
            raise CasprImportError(
                f'{path}: <cable_ideal name="{name}"> in cable set "{wanted}": force limits '
                f'[{lim[0]:g}, {lim[1]:g}] N differ from cable "{names[0]}"\'s '
                f"[{limits[0][0]:g}, {limits[0][1]:g}] N: a robot file has one force range"
            )
    f_min, f_max = limits[0]
    if not 0.0 <= f_min < f_max:
        raise CasprImportError(
            f'{path}: cable set "{wanted}": need 0 <= force_min < force_max, got '
            f"[{f_min:g}, {f_max:g}] N"
        )
    return {
        "a": np.array(a),
        "b": np.array(b),
        "names": tuple(names),
        "f_min": f_min,
        "f_max": f_max,
        "set": wanted,
    }


def read_caspr(bodies: str | Path, cables: str | Path, cable_set: str | None = None) -> CasprModel:
    """Read a single-body CASPR model (see the module docstring); ``cable_set``: the id of the
    cable set, default the file's ``default_cable_set``. Raises :class:`CasprImportError`."""
    body = _read_bodies(bodies)
    cab = _read_cables(cables, cable_set, body["com"])
    b = cab["b"]
    if body["motion"] == "planar" and body["offset"][2] != 0.0:
        # the plane of a PLANAR_XY joint is z = offset_z; rotations about z keep it
        b = b + np.array([0.0, 0.0, body["offset"][2]])
    return CasprModel(
        name=body["name"],
        joint=body["joint"],
        motion=body["motion"],
        home=body["home"],
        mass=body["mass"],
        center_of_mass=body["com"],
        inertia=body["inertia"],
        a=cab["a"],
        b=b,
        cable_names=cab["names"],
        f_min=cab["f_min"],
        f_max=cab["f_max"],
        cable_set=cab["set"],
        bodies=str(bodies),
        cables=str(cables),
    )


def scaled_defaults(f_min: float, f_max: float) -> dict[str, float]:
    """The documented defaults (docs/robot-file.md) of what a robot description without them
    needs, scaled from the IPAnema Mini by its force rating f_max.

    With lambda = sqrt(f_max / 25 N) (a cable's cross-section grows with the force it carries,
    so its diameter, and the drum made for it, with sqrt(f_max)):

    - ``k_c = 1140 f_max`` N: the Mini's 28500 N / 25 N, the same strain (0.088 %) at f_max;
    - ``eta = k_c * 200 / 28500`` N s: the Mini's damping time eta / k_c = 7.0 ms;
    - ``f_ref = (f_min + f_max) / 2``: the middle of the range, as the Mini's 17.5 N;
    - ``winch.radius = 0.01 lambda`` m; ``winch.torque_limit = 2.4 f_max r_w`` (the Mini's
      0.6 N m on 10 mm, 60 N = 2.4 f_max);
    - ``winch.inertia = 5e-6 lambda^4`` kg m^2 and ``winch.friction = 1e-4 lambda^4``
      N m s/rad: the winch as seen by the cable, J / r_w^2 and nu / r_w^2, grows with f_max, so
      the unloaded winch's acceleration at f_max and its friction force at a cable speed, as
      fractions of f_max, are the Mini's;
    - ``drive.kv = 2000 J``, ``drive.ki = 500 kv``: the plant's velocity loop at the Mini's
      2000 rad/s and its PI zero at 500 rad/s (plant_fmu.params.DriveParams);
    - ``cycle_time = 0.001`` s: the paper's PLC cycle, which the controllers' gains are for.
    """
    lam = math.sqrt(f_max / MINI_F_MAX)
    k_c = 28500.0 / MINI_F_MAX * f_max
    r_w = 0.01 * lam
    J = 5.0e-6 * lam**4
    return {
        "k_c": k_c,
        "eta": k_c * 200.0 / 28500.0,
        "f_ref": 0.5 * (f_min + f_max),
        "radius": r_w,
        "inertia": J,
        "friction": 1.0e-4 * lam**4,
        "torque_limit": 2.4 * f_max * r_w,
        "kv": 2000.0 * J,
        "ki": 500.0 * 2000.0 * J,
        "cycle_time": 0.001,
    }


#: Eq. 21's r1..r3 of the IPAnema Mini (positions, m) and the half-extents of its frame (the
#: bounding box of Table 1's a_i, m): :func:`default_points` scales the first by the second
MINI_POINTS = {"r1": (0.180, 0.140, 0.100), "r2": (0.180, 0.0, 0.0), "r3": (-0.140, 0.150, -0.035)}
MINI_HALF_EXTENT = (0.5315, 0.378, 0.447)


def default_points(model: CasprModel) -> dict[str, np.ndarray]:
    """Named points for a model that carries none (DEFAULT): r0 = home, and r1..r3 those of
    Eq. 21 relative to home, scaled per axis by the frame's half-extent over the Mini's, so that
    the lines of the paper's study reach as far into this frame as into the Mini's (a planar
    robot's in x, y; orientations those of home). Poses (n,)."""
    half = (model.a.max(axis=0) - model.a.min(axis=0)) / 2.0
    scale = half / np.asarray(MINI_HALF_EXTENT)
    points = {"r0": model.home.copy()}
    for name, r in MINI_POINTS.items():
        pose = model.home.copy()
        axes = 2 if model.motion == "planar" else 3
        pose[:axes] += (np.asarray(r) * scale)[:axes]
        points[name] = np.round(pose, 6)
    return points


def _fmt(x: float) -> str:
    """A float as TOML, round-tripping exactly (repr), integers with a '.0'."""
    x = float(x)
    if x == 0.0:
        return "0.0"
    return repr(x)


def _fmt_default(x: float) -> str:
    """A default value as TOML with 6 significant digits (it is a scaling rule, not a datum)."""
    text = f"{float(x):.6g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _vec(v: np.ndarray) -> str:
    return "[" + ", ".join(_fmt(x) for x in v) + "]"


def _quote(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def caspr_to_toml(
    bodies: str | Path,
    cables: str | Path,
    cable_set: str | None = None,
    name: str | None = None,
) -> str:
    """The text of a robot file (docs/robot-file.md) for a CASPR model (:func:`read_caspr`).

    Every value read from CASPR names its source element in a comment; every value CASPR does
    not carry is a default of :func:`scaled_defaults`, marked ``# DEFAULT`` with its reason.
    ``name`` overrides the link's name. Raises :class:`CasprImportError`.
    """
    model = read_caspr(bodies, cables, cable_set)
    d = scaled_defaults(model.f_min, model.f_max)
    dflt = {key: _fmt_default(value) for key, value in d.items()}
    planar = model.motion == "planar"
    lam = math.sqrt(model.f_max / MINI_F_MAX)
    src_b = Path(model.bodies).name
    src_c = Path(model.cables).name
    lines = [
        f"# {name or model.name}: m = {len(model.a)} cables, imported from the CASPR model",
        f"#   bodies: {model.bodies}",
        f'#   cables: {model.cables} (cable set "{model.cable_set}")',
        "# by `cdpr-fcn robot import-caspr` (cdpr/caspr.py; docs/caspr-import.md). Format:",
        "# docs/robot-file.md. SI units. Values read from CASPR name their element; values CASPR",
        "# does not carry are marked DEFAULT (cdpr.caspr.scaled_defaults, scaled from the IPAnema",
        f"# Mini by f_max: lambda = sqrt(f_max / 25 N) = {lam:.6g}); review them for your robot.",
        "",
        f"name = {_quote(name or model.name)}",
        f"cycle_time = {_fmt(d['cycle_time'])}  # DEFAULT: the paper's 1 ms PLC cycle, which the "
        "controllers are tuned for",
        f"gravity = [0.0, 0.0, {_fmt(-CASPR_GRAVITY)}]  # CASPR: SystemModel.GRAVITY_CONSTANT "
        "along -z of the base frame",
        "",
        "[home]",
        f'# {src_b}: <joint type="{model.joint}"> q_initial, plus <parent><location>'
        + (
            " (quaternion converted to Cardan XYZ angles)"
            if model.joint.endswith("QUATERNION")
            else ""
        ),
        f"pose = {_vec(model.home)}",
        "",
        "# DEFAULT (CASPR has no experiment points): r0 = home; r1..r3 those of Eq. 21 relative to",
        "# home, scaled per axis by the frame's half-extent over the IPAnema Mini's",
        "# (cdpr.caspr.default_points); `robot check` says which are wrench-feasible.",
        "[points]",
        *(f"{key} = {_vec(pose)}" for key, pose in default_points(model).items()),
        "",
        "# DEFAULT: the default motion of Trajectory.fmu goes home -> r2 (the line along x, as the",
        "# paper's trajectory 2); `robot check` reports whether it stays in the workspace.",
        "[trajectory]",
        'goal = "r2"',
        "",
        "[platform]",
    ]
    if planar:
        lines += [
            "# PLANAR_XY joint: x, y and the rotation about z (n = 3)",
            'motion = "planar"',
        ]
    lines += [
        f"mass = {_fmt(model.mass)}  # {src_b}: <mass>",
        f"center_of_mass = {_vec(model.center_of_mass)}  # {src_b}: <com_location>",
    ]
    if planar:
        lines.append(
            f"inertia = {_fmt(model.inertia[2, 2])}  # {src_b}: <Izz> about the centre of mass "
            "(a planar platform turns about z only)"
        )
    else:
        lines += [f"# {src_b}: <inertia> about the centre of mass", "inertia = ["]
        lines += [f"    {_vec(row)}," for row in model.inertia]
        lines.append("]")
    lines += [
        "",
        "[cables]",
        f"k_c = {dflt['k_c']}  # DEFAULT: 1140 f_max N, the Mini's strain at f_max (CASPR's "
        "ideal cables are rigid)",
        f"eta = {dflt['eta']}  # DEFAULT: k_c * 7.0 ms, the Mini's damping time",
        f"f_min = {_fmt(model.f_min)}  # {src_c}: <force_min>",
        f"f_max = {_fmt(model.f_max)}  # {src_c}: <force_max>",
        f"f_ref = {dflt['f_ref']}  # DEFAULT: (f_min + f_max) / 2, as the Mini's 17.5 N",
        "",
        "[winch]",
        f"radius = {dflt['radius']}  # DEFAULT: 0.01 m * lambda (drum grows with the cable)",
        f"inertia = {dflt['inertia']}  # DEFAULT: 5e-6 kg m^2 * lambda^4 (Mini's J / r_w^2 "
        "per N of f_max)",
        f"friction = {dflt['friction']}  # DEFAULT: 1e-4 N m s/rad * lambda^4",
        f"torque_limit = {dflt['torque_limit']}  # DEFAULT: 2.4 f_max r_w (the Mini's 0.6 N m)",
        "",
        "# DEFAULT: the plant's drive loops at the Mini's bandwidths for this winch inertia",
        "# (plant_fmu.params.DriveParams: kv = J * 2000 rad/s, ki = kv * 500 rad/s); the other",
        "# drive and sensor values are the plant's defaults.",
        "[drive]",
        f"kv = {dflt['kv']}  # DEFAULT",
        f"ki = {dflt['ki']}  # DEFAULT",
        "",
        f'# Cables of {src_c}, cable set "{model.cable_set}": a = the link-0 attachment (base',
        "# frame), b = the link-1 attachment in the joint frame (with attachment_reference=",
        '# "com" CASPR gives it from the centre of mass: com_location added). DEFAULT: point',
        "# anchors (pulley_radius 0; CASPR's ideal cables have none), so swivel_axis is unused.",
    ]
    for name_i, a_i, b_i in zip(model.cable_names, model.a, model.b, strict=True):
        lines += [
            "",
            "[[cable]]",
            f"# {_quote(name_i)}",
            f"a = {_vec(a_i)}",
            f"b = {_vec(b_i)}",
            "pulley_radius = 0.0  # DEFAULT",
            "swivel_axis = [0.0, 0.0, 1.0]  # DEFAULT (unused with pulley_radius 0)",
        ]
    text = "\n".join(lines) + "\n"
    return _with_default_acceleration(text, source=str(model.bodies))


def _with_default_acceleration(text: str, source: str) -> str:
    """``text`` with ``trajectory.a_max`` (DEFAULT) below the paper's 27 m/s^2 where half the
    force slack at home allows less along the default motion
    (:func:`cdpr.check.followable_acceleration`; a heavy platform on its force range, as
    CoGiRo's 91 kg, cannot follow the paper's motions)."""
    import tomllib

    from .forces import followable_acceleration
    from .robot import Robot, RobotFileError

    try:
        robot = Robot.from_dict(tomllib.loads(text), source=source)
        start = robot.spatial_pose(robot.home)
        d = robot.spatial_pose(robot.default_goal) - start
        a = followable_acceleration(robot, d / np.linalg.norm(d))
    except (RobotFileError, ValueError, ZeroDivisionError):
        return text  # robot check reports what is wrong
    if not 0.0 < a < robot.trajectory_a_max:
        return text
    a_max = math.floor(a * 10.0) / 10.0 if a >= 0.2 else a
    line = (
        f"a_max = {_fmt(a_max)}  # DEFAULT: half the force slack at home allows "
        f"{a:.3g} m/s^2 along the motion (the paper's 27 would saturate the cables)"
    )
    return text.replace('goal = "r2"\n', f'goal = "r2"\n{line}\n', 1)
