"""Arms loaded from URDF, with kinematics and dynamics from Pinocchio (SPEC §5).

A :class:`UrdfArm` is the serial chain from a URDF's root to a named tip frame, its
joints named in order (matched by name), its root placed at a base pose in the world.
Every term of eq. (3) comes from Pinocchio, none is written here:

* ``computeAllTerms``: M (CRBA), the joint Jacobians, forward kinematics, the bias
  accelerations (RNEA at zero q̈) and g;
* ``getFrameJacobian(…, LOCAL_WORLD_ALIGNED)``: the tip Jacobian, twist ``(v, ω)``
  of the tip frame's origin in world axes (:mod:`coopmanip.model.interface`);
* ``getFrameClassicalAcceleration(…, LOCAL_WORLD_ALIGNED)`` at zero q̈: ``J̇ q̇``;
* ``computeCoriolisMatrix``: the Christoffel-form C (``Ṁ − 2C`` skew);
* ``computeJointJacobiansTimeVariation`` + ``getFrameJacobianTimeVariation``: ``J̇``.

The base pose is folded into the placement of the chain's first joint, so Pinocchio
works in world coordinates directly and gravity is the world's.

The plant's parameter error is applied to the URDF text itself
(:func:`scale_inertials`), so the URDF the plant used can be written out
(``UrdfArm.urdf``, SPEC §5 ``model.json``). Pinocchio is imported only here, and only
when an arm is built.

Reading a URDF (:func:`read_urdf` for a file, :func:`parse_urdf` for its text) is Pinocchio's
(urdfdom): the file is taken as it comes (transmissions, gazebo tags and other unknown tags,
meshes that do not exist, continuous and fixed joints), and refused, with one line naming the
element, where it cannot give a sound model:

* a file that is not a regular file, is over :data:`MAX_URDF_BYTES` (checked before it is
  read), is not UTF-8 text, or has more than :data:`MAX_URDF_LINKS` links; text that is not
  well-formed XML, or has a document type declaration (``<!DOCTYPE``/``<!ENTITY``: URDF
  parsers do not expand entities, so their values would be dropped);
* anything urdfdom reports as an error, even where it goes on (it drops an ``<inertial>`` it
  cannot read, e.g. ``<mass value="8.058 ">``, and leaves the link massless);
* links that are not one tree (a closed loop, a cycle, a link off the root's tree);
* on the arm's chain: a mimic joint, a joint that is neither revolute nor continuous, a link
  with a negative mass, a zero mass with a non-zero inertia, or an inertia tensor that is not
  positive definite or breaks the triangle inequality (a zero tensor, a point mass or a
  massless frame, is accepted), position limits with lower above upper.

A continuous joint (Pinocchio's unbounded revolute, coordinates (cos, sin)) becomes a revolute
joint without position limits: one angle, as in scenarios, ``model.json`` and trajectories.

Locked joints (SPEC §9, ``UrdfArm(..., locked={name: value})``, degrees or, for a prismatic joint,
metres) are held at their values by Pinocchio's ``buildReducedModel``, with the joints off the chain
(at zero): the arm is the chain that remains. Refused naming ``locked.NAME``: a name that is not a
moving joint of the URDF, a joint off the chain to the tip, a mimic joint, a joint neither revolute,
continuous nor prismatic, a value outside the joint's limits or not finite, a locked joint also named
in ``joints``; locking the whole chain names ``locked``.
"""

from __future__ import annotations

import dataclasses
import difflib
import errno
import os
import re
import stat
import tempfile
import threading
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coopmanip.model.chain_kernels import IK_DONE, IK_FIRST, NewtonIterate, NewtonSettings, newton_advance
from coopmanip.model.interface import (
    DEFAULT_COULOMB_VELOCITY,
    IK_MAX_ITERATIONS,
    IK_MAX_STEP,
    IK_MIN_SIGMA,
    IK_ROUND_OFF,
    IK_TOLERANCE,
    ArmTerms,
    KinematicsError,
    friction_law,
    newton_inverse_kinematics,
    singular_pose,
    unreached_pose,
)
from coopmanip.model.objects import rotation_rpy, transform

__all__ = ["UrdfArm", "UrdfError", "ArmKinematicsError", "TipSolver", "scale_inertials", "arm_record", "read_urdf",
           "parse_urdf", "chain_joints", "MAX_URDF_BYTES", "MAX_URDF_LINKS", "MAX_URDF_VALUE"]


def tip_error(target, T) -> np.ndarray:
    """The pose error ``[p* − p; log(R* Rᵀ)]`` (world axes, the twist's coordinates) of the tip transform ``T``
    against ``target``: what Newton's method drives to zero (the compiled solver's error, for any joint count)."""
    e = np.empty(6)
    e[:3] = target[:3, 3] - T[:3, 3]
    e[3:] = _pinocchio().log3(target[:3, :3] @ T[:3, :3].T)
    return e


class UrdfError(ValueError):
    """A URDF or an arm description that cannot give the requested arm; the message names the field."""


_PINOCCHIO = []  # the module, once imported


def _pinocchio():
    if _PINOCCHIO:
        return _PINOCCHIO[0]
    try:
        import pinocchio
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise UrdfError(
            "URDF arms need Pinocchio, a dependency of coopmanip: install it with `pip install pin`"
        ) from err
    _PINOCCHIO.append(pinocchio)
    return pinocchio


#: The largest URDF file or text accepted (bytes; 2 MiB). Robots' URDFs are far smaller (the largest of
#: example-robot-data, TIAGo dual, is 0.2 MB); the size is checked before a file is read.
MAX_URDF_BYTES = 2 * 1024 * 1024
#: The most ``<link>`` elements accepted: Pinocchio's URDF parser takes time quadratic in the links
#: (10 000 links: about 36 s on these machines); robots have a few hundred at most.
MAX_URDF_LINKS = 1000
#: The largest magnitude of a length (m), mass (kg) or inertia (kg m²) on an arm's chain (the bound of
#: scenario numbers): beyond it the dynamics overflow (a 1e308 m origin makes M NaN).
MAX_URDF_VALUE = 1e6


def read_urdf(path) -> str:
    """The text of a URDF file (the only file access of this module).

    Refused (:class:`UrdfError` naming ``urdf``): a missing file, a symbolic link loop, a folder,
    device or pipe, a file over :data:`MAX_URDF_BYTES` (before anything is read; at most that many
    bytes are ever read), binary data or text that is not UTF-8.
    """
    shown = str(path)
    p = Path(path).expanduser()
    try:
        info = p.stat()
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise UrdfError(f"urdf: {shown!r} is a loop of symbolic links; point the link at a URDF file") from None
        if err.errno in (errno.ENOENT, errno.ENOTDIR):
            raise UrdfError(f"urdf: no such file {shown!r}") from None
        raise UrdfError(f"urdf: cannot read {shown!r}: {err.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise UrdfError(f"urdf: {shown!r} is not a regular file (a folder, device or pipe); give a URDF file")
    if info.st_size > MAX_URDF_BYTES:
        raise UrdfError(f"urdf: {shown!r} is {info.st_size / 2**20:.1f} MiB, over the {MAX_URDF_BYTES // 2**20} MiB "
                        "limit for a URDF; give the robot's URDF (without embedded data)")
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_URDF_BYTES + 1)
    except OSError as err:
        raise UrdfError(f"urdf: cannot read {shown!r}: {err.strerror}") from None
    if len(data) > MAX_URDF_BYTES:  # it grew after stat
        raise UrdfError(f"urdf: {shown!r} is over the {MAX_URDF_BYTES // 2**20} MiB limit for a URDF")
    nul = data.find(b"\0")
    if nul >= 0:
        raise UrdfError(f"urdf: {shown!r} is a binary file (a NUL byte at {nul}), not a URDF; "
                        "give the robot's .urdf (XML text)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise UrdfError(f"urdf: {shown!r} is not UTF-8 text (byte {err.start}); a binary file? give the robot's "
                        ".urdf (XML text, UTF-8)") from None


#: Pinocchio joint models accepted as revolute joints (nq = nv = 1), and the continuous (unbounded)
#: ones, (cos, sin) coordinates, with the revolute model each becomes (one angle, no position limits).
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
_CONTINUOUS = {"JointModelRUBX": "JointModelRX", "JointModelRUBY": "JointModelRY", "JointModelRUBZ": "JointModelRZ",
               "JointModelRevoluteUnboundedUnaligned": "JointModelRevoluteUnaligned"}
_JOINT_KIND = {"JointModelPX": "prismatic", "JointModelPY": "prismatic", "JointModelPZ": "prismatic",
               "JointModelPrismaticUnaligned": "prismatic", "JointModelPlanar": "planar",
               "JointModelFreeFlyer": "floating"}


@dataclass(frozen=True)
class ParsedUrdf:
    """Pinocchio's model of a URDF text (``model``, read-only: copy it to change it) and the text's
    ``<robot>`` element (``root``, for what urdfdom does not keep: mimic tags, each link's own inertial)."""

    model: object
    root: ET.Element

    def links(self) -> dict[str, ET.Element]:
        return {el.get("name"): el for el in self.root.findall("link")}

    def joints(self) -> dict[str, ET.Element]:
        return {el.get("name"): el for el in self.root.findall("joint")}


_STDERR_LOCK = threading.Lock()


def _pinocchio_model(pin, text: str):
    """``(model or None, Pinocchio's exception text or None, urdfdom's error lines)``, the C++ parser's
    stderr captured (never shown: its errors become one line of ours)."""
    with _STDERR_LOCK, tempfile.TemporaryFile() as sink:
        try:
            saved = os.dup(2)
        except OSError:  # stderr is closed: capture into the sink all the same, and close it again after
            saved = None
        try:
            os.dup2(sink.fileno(), 2)
            try:
                model, failure = pin.buildModelFromXML(text), None
            except (RuntimeError, ValueError) as err:
                model, failure = None, str(err)
        finally:
            if saved is None:
                if sink.fileno() != 2:  # (the sink itself may have taken the free descriptor 2)
                    os.close(2)
            else:
                os.dup2(saved, 2)
                os.close(saved)
        sink.seek(0)
        noise = sink.read(64 * 1024).decode("utf-8", "replace")
    errors = [line.split(":", 1)[1].strip() for line in noise.splitlines() if line.startswith("Error:")]
    return model, failure, errors


#: urdfdom's lines that add nothing to the one before (dropped from messages).
_GENERIC = ("joint xml is not initialized correctly", "The XML stream does not contain a valid URDF model.")


def _parser_message(errors: list[str]) -> str:
    """urdfdom's error lines as one clause naming the element (link or joint) where it names one."""
    lines = [e.rstrip(".") for e in errors if e not in _GENERIC] or [e.rstrip(".") for e in errors]
    subject = None
    for line in lines:
        m = re.search(r"\b([Ll]ink|[Jj]oint) (?:\[([^\]]*)\]|'([^']*)')", line)
        if m:
            subject = f"{m.group(1).lower()} {m.group(2) if m.group(2) is not None else m.group(3)!r}"
            break
    reason = "; ".join(dict.fromkeys(lines[:2]))
    return (f"{subject}: " if subject else "") + f"the URDF parser (urdfdom) rejects it: {reason}"


def _tree_problem(parsed_root: ET.Element, model) -> str | None:
    """Where the links are not one tree (a URDF's links and joints must be): ``None`` when they are."""
    links = [el.get("name") for el in parsed_root.findall("link")]
    parents: dict[str, list[str]] = {}
    for joint in parsed_root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        name, p, c = joint.get("name"), parent.get("link"), child.get("link")
        if p == c:
            return f"joint {name!r} has link {p!r} as both parent and child: a loop; a URDF is a tree of links"
        parents.setdefault(c, []).append(name)
    for link, joints in parents.items():
        if len(joints) > 1:
            return (f"link {link!r} is the child of joints {joints}: a closed kinematic loop; a URDF is a tree of "
                    "links (keep one of those joints)")
    if model is not None:
        pin = _pinocchio()
        bodies = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
        lost = [name for name in links if name not in bodies]
        if lost:
            root = model.frames[1].name if model.nframes > 1 else "?"
            return (f"links {lost[:10]}{' …' if len(lost) > 10 else ''} are not connected to the root link {root!r} "
                    "(their joints form a cycle); a URDF is one tree of links")
    return None


def _limit_problem(parsed_root: ET.Element) -> str | None:
    for joint in parsed_root.findall("joint"):
        limit = joint.find("limit")
        for key in ("effort", "velocity"):
            try:
                value = float(limit.get(key, "0")) if limit is not None else 0.0
            except ValueError:
                continue
            if value < 0:
                return f"joint {joint.get('name')!r}: <limit {key}> is {value:g}; a limit must be ≥ 0"
    return None


def parse_urdf(text: str) -> ParsedUrdf:
    """Pinocchio's model of URDF text, or :class:`UrdfError` (``urdf: …``, one line) naming what to fix
    (module docstring: what is refused, and why)."""
    if not isinstance(text, str) or not text.lstrip().startswith("<"):
        raise UrdfError("urdf: expected URDF text (XML starting with '<'); to load a file use UrdfArm.from_file(path)")
    if len(text) > MAX_URDF_BYTES:
        raise UrdfError(f"urdf: the URDF text is over the {MAX_URDF_BYTES // 2**20} MiB limit for a URDF")
    if "\0" in text:
        raise UrdfError("urdf: binary data (a NUL character), not a URDF; give the robot's .urdf (XML text)")
    pin = _pinocchio()
    check = xml.parsers.expat.ParserCreate()
    count = [0, 0]  # depth, links

    def doctype(*_):
        raise UrdfError("urdf: the URDF has a document type declaration (<!DOCTYPE …>, entities): URDF parsers do "
                        "not expand entities, so their values would be dropped; remove the DOCTYPE and write the "
                        "values out")

    def start(name, _attrs):
        count[0] += 1
        if name == "link" and count[0] == 2:
            count[1] += 1
            if count[1] > MAX_URDF_LINKS:
                raise UrdfError(f"urdf: more than {MAX_URDF_LINKS} links; a robot arm's URDF has far fewer (the "
                                "parser's time grows with the square of the links)")

    def end(_name):
        count[0] -= 1

    check.StartDoctypeDeclHandler = doctype
    check.EntityDeclHandler = doctype
    check.StartElementHandler = start
    check.EndElementHandler = end
    try:
        check.Parse(text, True)
    except xml.parsers.expat.ExpatError as err:
        raise UrdfError(f"urdf: not valid XML ({xml.parsers.expat.ErrorString(err.code)}: line {err.lineno}, "
                        f"column {err.offset + 1}); fix the URDF file") from None
    try:
        root = ET.fromstring(text)  # namespace-aware: a prefix without its declaration (``<a:b>``) fails here only
    except ET.ParseError as err:
        line, column = err.position
        raise UrdfError(f"urdf: not valid XML ({str(err).split(':')[0]}: line {line}, column {column + 1}); fix the "
                        "URDF file") from None
    model, failure, errors = _pinocchio_model(pin, text)
    if errors:
        raise UrdfError(f"urdf: {_parser_message(errors)}; fix the URDF")
    problem = _tree_problem(root, model) or (_limit_problem(root) if model is None else None)
    if problem:
        raise UrdfError(f"urdf: {problem}")
    if model is None:
        raise UrdfError(f"urdf: Pinocchio cannot build a model of it ({failure}); fix the URDF")
    return ParsedUrdf(model, root)


def _tip_frame(pin, model, name: str) -> int:
    """The id of the frame ``name`` means: the link (body) frame first, then a joint's frame."""
    if not isinstance(name, str) or not name:
        raise UrdfError(f"tip_frame: expected a link name, got {name!r}")
    for kind in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT, pin.FrameType.JOINT):
        if model.existFrame(name, kind):
            return model.getFrameId(name, kind)
    if model.existFrame(name):  # another kind (an operational frame)
        return model.getFrameId(name)
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    near = difflib.get_close_matches(name, [f.name for f in model.frames if f.name != "universe"], 3)
    shown = links if len(links) <= 30 else links[:30] + [f"… {len(links) - 30} more"]
    hint = f"did you mean {' or '.join(map(repr, near))}? " if near else ""
    raise UrdfError(f"tip_frame: {name!r} is not a link or joint of the URDF; {hint}its links are {shown}")


def _origin(element: ET.Element) -> np.ndarray:
    """The ``<origin xyz>`` of a joint or inertial as urdfdom read it (zeros where absent)."""
    origin = element.find("origin")
    try:
        return np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) if origin is not None else np.zeros(3)
    except ValueError:
        return np.zeros(3)


def _massless(inertial: ET.Element | None) -> bool:
    """Whether an ``<inertial>`` (already checked by :func:`_inertial_problem`) has zero mass and inertia."""
    if inertial is None:
        return True
    mass, tensor = inertial.find("mass"), inertial.find("inertia")
    values = [mass.get("value", "0")] if mass is not None else []
    values += [tensor.get(k, "0") for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")] if tensor is not None else []
    return all(float(v) == 0 for v in values)


def _inertial_problem(link: str, inertial: ET.Element | None) -> str | None:
    """What is wrong with one link's ``<inertial>`` (``None``: a sound rigid body, point mass or massless frame)."""
    if inertial is None:
        return None
    mass, tensor = inertial.find("mass"), inertial.find("inertia")
    try:
        m = float(mass.get("value")) if mass is not None else 0.0
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        xx, xy, xz, yy, yz, zz = (float(tensor.get(k, "0")) if tensor is not None else 0.0 for k in keys)
    except (TypeError, ValueError):
        return f"link {link!r}: its <inertial> is not numbers"
    I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    com = _origin(inertial)
    if not (np.isfinite(m) and np.all(np.isfinite(I))):
        return f"link {link!r}: its <inertial> has a value that is not finite"
    if max(abs(m), np.abs(I).max(), np.abs(com).max()) > MAX_URDF_VALUE:
        return (f"link {link!r}: its <inertial> has a value beyond ±{MAX_URDF_VALUE:g} (mass {m:g} kg, inertia up to "
                f"{np.abs(I).max():g} kg m², COM {com.tolist()} m); give SI units (kg, m)")
    if m < 0 or (m == 0 and np.any(I != 0)):
        return (f"link {link!r}: <mass value> is {m:g}; a link's mass must be > 0 (or 0 with a zero <inertia>: a "
                "massless frame)")
    if np.any(I != 0):
        ev = np.linalg.eigvalsh(I)
        if not ev[0] > 0:
            return (f"link {link!r}: <inertia> is not positive definite (principal moments {ev.tolist()}); give "
                    "the link's inertia tensor about its COM (kg m²)")
        if ev[0] + ev[1] < ev[2] * (1 - 1e-6):
            return (f"link {link!r}: <inertia> breaks the triangle inequality (principal moments {ev.tolist()}: "
                    f"{ev[0]:.4g} + {ev[1]:.4g} < {ev[2]:.4g}), which no rigid body has; fix the inertia tensor")
    return None


def _chain(parsed: ParsedUrdf, tip_frame: str, joints: tuple[str, ...] = (),
           locked: tuple[tuple[str, float], ...] = ()) -> tuple[int, list[int], dict[int, np.ndarray]]:
    """The tip frame's id, the ids of the joints that move from the root to it (root first) in Pinocchio's model
    of the whole URDF, and the locked joints' coordinates (:func:`_locked_coordinates`); the moving joints checked
    (:func:`_check_chain`) against ``joints`` (empty: the chain's own, less the locked ones)."""
    pin = _pinocchio()
    full = parsed.model
    tip = _tip_frame(pin, full, tip_frame)
    chain = [int(j) for j in full.supports[full.frames[tip].parentJoint]][1:]  # root to tip, universe dropped
    if not chain:
        raise UrdfError(f"tip_frame: {tip_frame!r} is fixed to the URDF root (no moving joint between them); "
                        "give the frame at the arm's end")
    fixed = _locked_coordinates(parsed, tip_frame, locked, chain)
    for name in joints:
        if isinstance(name, str) and full.existJointName(name) and full.getJointId(name) in fixed:
            raise UrdfError(f"locked.{name}: the joint is also named in joints; a locked joint does not move: "
                            "remove it from joints or from locked")
    moving = [j for j in chain if j not in fixed]
    if not moving:
        raise UrdfError(f"locked: every moving joint of the chain to {tip_frame!r} is locked "
                        f"({[full.names[j] for j in chain]}); leave at least one joint free")
    _check_chain(parsed, tip_frame, tuple(joints), moving)
    return tip, moving, fixed


def chain_joints(parsed: ParsedUrdf, tip_frame: str, joints=(), locked=()) -> tuple[str, ...]:
    """The moving joints from the URDF root to ``tip_frame``, root first (fixed joints are frames, ``locked``
    joints too: :class:`UrdfArm`), with the chain's refusals of :class:`UrdfArm` (joint kinds, mimic joints,
    inertials, limits, locks; ``joints``, when given, must be exactly those)."""
    _, chain, _ = _chain(parsed, tip_frame, tuple(joints), _locked_pairs(locked))
    return tuple(parsed.model.names[j] for j in chain)


#: The joint models a lock accepts: revolute (value in degrees), continuous (degrees) and prismatic (metres).
_LOCKABLE = _REVOLUTE + tuple(_CONTINUOUS) + ("JointModelPX", "JointModelPY", "JointModelPZ",
                                              "JointModelPrismaticUnaligned")


def _locked_pairs(locked) -> tuple[tuple[str, float], ...]:
    """``locked`` (a mapping or ``(name, value)`` pairs) as pairs in the order given; refused naming the field:
    a name that is not a string, a name given twice, a value that is not a finite number."""
    if locked is None:
        return ()
    items = list(locked.items()) if hasattr(locked, "items") else list(locked)
    pairs, seen = [], set()
    for item in items:
        if not (isinstance(item, tuple | list) and len(item) == 2 and isinstance(item[0], str) and item[0]):
            raise UrdfError(f"locked: expected joint names and their values (a table name = value), got {item!r}")
        name, value = item
        if name in seen:
            raise UrdfError(f"locked.{name}: given twice; lock each joint once")
        seen.add(name)
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise UrdfError(f"locked.{name}: expected a number (deg for a revolute joint, m for a prismatic one), "
                            f"got {value!r}")
        if not np.isfinite(value):
            raise UrdfError(f"locked.{name}: {value!r} is not a finite number; give the joint's angle (deg) or, "
                            "for a prismatic joint, its position (m)")
        pairs.append((name, float(value)))
    return tuple(pairs)


def _locked_coordinates(parsed: ParsedUrdf, tip_frame: str, locked: tuple[tuple[str, float], ...],
                        chain: list[int]) -> dict[int, np.ndarray]:
    """The joint id → Pinocchio coordinates of each locked joint (a revolute joint's angle from degrees, a
    continuous joint's (cos, sin), a prismatic joint's position in metres), refused naming ``locked.NAME``:
    a name that is not a moving joint of the URDF (the movable ones listed), a joint off the chain from the
    root to ``tip_frame``, a mimic joint, a joint of another kind, a value outside the joint's limits."""
    pin = _pinocchio()
    full = parsed.model
    chain_names = [full.names[j] for j in chain]
    elements = parsed.joints()
    out: dict[int, np.ndarray] = {}
    for name, value in locked:
        if not full.existJointName(name):
            movable = list(full.names[1:])
            shown = movable if len(movable) <= 30 else movable[:30] + [f"… {len(movable) - 30} more"]
            if full.existFrame(name, pin.FrameType.FIXED_JOINT):
                why = "a fixed joint already"
            else:
                near = difflib.get_close_matches(name, movable, 3)
                why = "not a joint of the URDF" + (f" (did you mean {' or '.join(map(repr, near))}?)" if near else "")
            raise UrdfError(f"locked.{name}: {why}; its movable joints are {shown}")
        j = int(full.getJointId(name))
        if j not in chain:
            raise UrdfError(f"locked.{name}: not on the chain from the URDF root to tip_frame {tip_frame!r} (joints "
                            f"off it are held at zero); that chain has joints {chain_names}")
        element = elements.get(name)
        mimic = element.find("mimic") if element is not None else None
        if mimic is not None:
            raise UrdfError(f"locked.{name}: a mimic joint (it follows {mimic.get('joint')!r}) cannot be locked on "
                            "its own; remove its <mimic>, or lock the joint it follows")
        jm = full.joints[j]
        kind = jm.shortname()
        if kind not in _LOCKABLE:
            raise UrdfError(f"locked.{name}: the joint is {_JOINT_KIND.get(kind, kind)}; only revolute, continuous "
                            "and prismatic joints can be locked")
        revolute = _JOINT_KIND.get(kind) != "prismatic"
        q = np.radians(value) if revolute else value
        if kind in _CONTINUOUS:
            out[j] = np.array([np.cos(q), np.sin(q)])
            continue
        lower, upper = full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q]
        if not lower - 1e-9 <= q <= upper + 1e-9:  # (1e-9: a limit given in degrees, rounded)
            unit, show = ("°", np.degrees) if revolute else (" m", float)
            raise UrdfError(f"locked.{name}: {value:g}{unit} is outside the joint's limits "
                            f"[{show(lower):.6g}{unit}, {show(upper):.6g}{unit}]; give a value within them")
        out[j] = np.array([q])
    return out


@dataclass
class _Workspace:
    """Pinocchio's model and data of one arm, and the gravity last written into the model.

    Like Pinocchio's Data, a scratch area of evaluations, not part of the arm's value.
    """

    model: object
    data: object
    frame: int
    gravity: np.ndarray
    gravity_key: object = None  # the gravity argument last written (identity check before comparing values)
    R: np.ndarray | None = None  # views of data.oMf[frame]: the tip rotation and position after any FK
    p: np.ndarray | None = None
    M: np.ndarray | None = None  # views of data.M and data.nle (written by computeAllTerms)
    nle: np.ndarray | None = None
    g: np.ndarray | None = None
    solver: object = None  # the arm's TipSolver, made on first use
    locked: tuple = ()  # (name, rad or m) of each locked joint, root first


def _as_floats(values, name: str, n: int | None = None, *, default=None) -> tuple[float, ...]:
    if default is not None and np.size(values) == 0:
        return default
    out = tuple(float(v) for v in np.ravel(np.asarray(values, dtype=float)))
    if n is not None and len(out) != n:
        raise UrdfError(f"{name}: expected {n} values, got {len(out)}")
    if not all(np.isfinite(out)):
        raise UrdfError(f"{name}: values must be finite, got {out}")
    return out


@dataclass(frozen=True)
class UrdfArm:
    """A serial arm from URDF text (immutable value; Pinocchio evaluates it).

    ``urdf``: the URDF text (:meth:`from_file` reads a file; :func:`parse_urdf` says what is
    refused). ``tip_frame``: the frame whose origin is the grasp point and whose pose the
    grasp fixes: a link (its frame first where a joint has the same name) or a joint.
    ``joints``: the names of the revolute or continuous joints on the chain from the URDF
    root to ``tip_frame``, root first; every moving joint of that chain (fixed joints are
    frames) that is not ``locked``, and by default (empty) exactly those; joints off the chain
    are locked at zero.
    A continuous joint is one angle without position limits. ``base``: the pose of the URDF root in the world,
    ``(x, y, z, roll, pitch, yaw)`` (m, rad). Per joint, in the order of ``joints``:
    ``passive`` flags, ``viscous`` (N m s) and ``coulomb`` (N m) friction
    (``−(viscous·q̇ + coulomb·tanh(q̇/coulomb_velocity))``, SPEC §4) and the actuator
    ``deadzone`` (N m; :func:`coopmanip.plant.actuator_torque`). ``q_home`` seeds the
    inverse kinematics when no previous solution is given (default zeros), and so picks
    the branch; ``ik_min_sigma`` is the refusal threshold on the tip Jacobian's smallest
    singular value (:data:`coopmanip.model.interface.IK_MIN_SIGMA`).

    ``locked``: joints of the chain held fixed, ``{name: value}`` (a mapping or pairs) in **degrees** for a
    revolute or continuous joint and **metres** for a prismatic one, within the joint's position limits. The
    arm is the chain that remains (Pinocchio's ``buildReducedModel`` with the locked joints at those values,
    as if the URDF declared each ``fixed`` with its origin moved by the value along its axis): ``joints`` and
    every per-joint value (``passive``, friction, ``deadzone``, ``q_home``, limits) are those of the joints
    that still move. Kept root first (:attr:`locked_coordinates`: the values in radians and metres).

    Evaluations run in a Pinocchio model and data held by the value (like Pinocchio's
    Data: a scratch area), so one arm value must not be evaluated from two threads at once.
    """

    urdf: str
    tip_frame: str
    joints: tuple[str, ...] = ()
    base: tuple[float, ...] = (0.0,) * 6
    passive: tuple[bool, ...] = ()
    viscous: tuple[float, ...] = ()
    coulomb: tuple[float, ...] = ()
    coulomb_velocity: float = DEFAULT_COULOMB_VELOCITY
    deadzone: tuple[float, ...] = ()
    q_home: tuple[float, ...] = ()
    ik_min_sigma: float = IK_MIN_SIGMA
    locked: tuple[tuple[str, float], ...] = ()
    _ws: _Workspace = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints or ())
        if not all(isinstance(j, str) for j in joints):
            raise UrdfError(f"joints: expected joint names, got {self.joints}")
        set_("joints", joints)
        set_("base", _as_floats(self.base, "base", 6))
        given = dict(_locked_pairs(self.locked))
        set_("locked", tuple(given.items()))
        ws = _build_workspace(self)
        set_("locked", tuple((name, given[name]) for name, _ in ws.locked))  # root first
        set_("joints", tuple(ws.model.names[1:]))  # the chain's (the names given, or by default)
        n = len(self.joints)
        passive = tuple(bool(p) for p in np.ravel(self.passive)) if np.size(self.passive) else (False,) * n
        if len(passive) != n:
            raise UrdfError(f"passive: expected {n} flags (one per joint of {list(joints)}), got {len(passive)}")
        set_("passive", passive)
        set_("viscous", _as_floats(self.viscous, "viscous", n, default=(0.0,) * n))
        set_("coulomb", _as_floats(self.coulomb, "coulomb", n, default=(0.0,) * n))
        set_("deadzone", _as_floats(self.deadzone, "deadzone", n, default=(0.0,) * n))
        set_("q_home", _as_floats(self.q_home, "q_home", n, default=(0.0,) * n))
        if min(self.viscous, default=0.0) < 0 or min(self.coulomb, default=0.0) < 0:
            raise UrdfError("viscous, coulomb: friction coefficients must be ≥ 0")
        if min(self.deadzone, default=0.0) < 0:
            raise UrdfError(f"deadzone: must be ≥ 0, got {self.deadzone}")
        if not self.coulomb_velocity > 0:
            raise UrdfError(f"coulomb_velocity: must be > 0, got {self.coulomb_velocity}")
        if not self.ik_min_sigma >= 0:
            raise UrdfError(f"ik_min_sigma: must be ≥ 0, got {self.ik_min_sigma}")
        set_("_ws", ws)

    def __getstate__(self) -> dict:
        """Pickled without the workspace (its views point into this process's Pinocchio data)."""
        return {k: v for k, v in self.__dict__.items() if k != "_ws"}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_ws", _build_workspace(self))

    @classmethod
    def from_file(cls, path, tip_frame: str, joints=(), **options) -> "UrdfArm":
        """The arm of the URDF file at ``path`` (its text is kept in ``urdf``; :func:`read_urdf`)."""
        return cls(read_urdf(path), tip_frame, tuple(joints), **options)

    def with_parameter_error(self, *, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> "UrdfArm":
        """The same arm with every link's mass and inertia tensor scaled, in its URDF text."""
        return dataclasses.replace(self, urdf=scale_inertials(self.urdf, mass_scale=mass_scale,
                                                              inertia_scale=inertia_scale))

    # -- the arm interface (coopmanip.model.interface.ArmModel) --

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def n_twist(self) -> int:
        return 6

    @property
    def locked_coordinates(self) -> dict[str, float]:
        """Each locked joint's value, root first: radians (revolute, continuous) or metres (prismatic)."""
        return dict(self._ws.locked)

    # -- the URDF's <limit> values, per joint in the order of ``joints`` (SPEC §8) --

    @property
    def effort_limit(self) -> np.ndarray:
        """Each joint's ``<limit effort>`` (N m): what its drive can deliver; ``inf`` where the URDF gives none
        or zero (unlimited)."""
        e = np.array(self._ws.model.upperEffortLimit, dtype=float)
        return np.where(e > 0, e, np.inf)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Each joint's ``<limit velocity>`` (rad/s); ``inf`` where the URDF gives none or zero."""
        v = np.array(self._ws.model.upperVelocityLimit, dtype=float)
        return np.where(v > 0, v, np.inf)

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` (rad) of each joint's ``<limit>``; ``∓inf`` for a continuous joint."""
        m = self._ws.model
        return np.array(m.lowerPositionLimit, dtype=float), np.array(m.upperPositionLimit, dtype=float)

    def _set_gravity(self, gravity) -> None:
        ws = self._ws
        if gravity is ws.gravity_key:
            return
        g = np.asarray(gravity, dtype=float)
        if not np.array_equal(g, ws.gravity):
            pin = _pinocchio()
            ws.model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
            ws.gravity = g.copy()
        ws.gravity_key = gravity if isinstance(gravity, tuple) else None

    def tip_pose(self, q) -> np.ndarray:
        """4 × 4 transform of the tip frame in the world."""
        pin = _pinocchio()
        ws = self._ws
        pin.forwardKinematics(ws.model, ws.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(ws.model, ws.data, ws.frame).homogeneous

    def tip_jacobian(self, q) -> np.ndarray:
        """6 × n Jacobian of the tip twist ``(v, ω)``, world axes (LOCAL_WORLD_ALIGNED)."""
        pin = _pinocchio()
        ws = self._ws
        return pin.computeFrameJacobian(ws.model, ws.data, np.asarray(q, dtype=float), ws.frame,
                                        pin.LOCAL_WORLD_ALIGNED)

    def terms(self, q, dq, gravity) -> ArmTerms:
        """``J, J̇, J̇q̇, M, C, g`` from Pinocchio (module docstring), world gravity ``gravity``."""
        pin = _pinocchio()
        ws = self._ws
        model, data, f = ws.model, ws.data, ws.frame
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        self._set_gravity(gravity)
        pin.computeAllTerms(model, data, q, dq)
        pin.updateFramePlacement(model, data, f)
        J = pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)
        # data.a holds the RNEA accelerations at zero q̈ after computeAllTerms: J̇ q̇
        Jdot_qdot = np.array(pin.getFrameClassicalAcceleration(model, data, f, pin.LOCAL_WORLD_ALIGNED).vector)
        M, g = data.M.copy(), data.g.copy()
        C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, f, pin.LOCAL_WORLD_ALIGNED)
        return ArmTerms(J, Jdot, Jdot_qdot, M, C, g)

    def inverse_kinematics(self, pose, *, q_near=None, elbow: int | None = None) -> np.ndarray:
        """Newton's method on the tip transform ``pose`` from ``q_near`` (continuity) or ``q_home``.

        The error is ``[p* − p; log(R* Rᵀ)]`` (world axes, the twist's coordinates);
        ``elbow`` is not used (the seed picks the branch). Refuses, naming the pose, a
        pose not reached or one where the Jacobian's smallest singular value is below
        ``ik_min_sigma``. The iteration is :func:`~coopmanip.model.interface.newton_inverse_kinematics`'s
        (same tolerances, step limit and refusals), run by :meth:`solve_tip`.
        """
        target = np.asarray(pose, dtype=float)
        q0 = self.q_home if q_near is None else q_near
        if self.n == 6:
            return self.solve_tip(target[:3, :3], target[:3, 3], q0)[0]
        return newton_inverse_kinematics(lambda q: tip_error(target, self.tip_pose(q)), self.tip_jacobian, q0,
                                         target, min_sigma=self.ik_min_sigma)

    def solve_tip(self, R_target, p_target, q_seed) -> tuple[np.ndarray, np.ndarray]:
        """Inverse kinematics to the tip rotation ``R_target`` and position ``p_target`` from ``q_seed``.

        Returns ``(q, J)``: the joints and the tip Jacobian there. :func:`solve_tips` for one arm.
        """
        ws = self._ws
        if ws.solver is None:
            ws.solver = TipSolver((self,))
        q, J = ws.solver(np.reshape(np.asarray(R_target, float), (1, 3, 3)),
                         np.reshape(np.asarray(p_target, float), (1, 3)), q_seed)
        return q, J[0]

    # -- the fast interface (spatial plant): Pinocchio's results left in the workspace --

    def tip_views(self) -> tuple[np.ndarray, np.ndarray]:
        """``(R, p)``: views of the tip frame's rotation and position in Pinocchio's data, updated by every
        forward kinematics of this arm (:meth:`tip_kinematics`, :meth:`tip_pose`, :meth:`terms`)."""
        return self._ws.R, self._ws.p

    def dynamics_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, C q̇ + g, g)``: views of Pinocchio's data, written by ``computeAllTerms``
        (:meth:`dynamics_function`)."""
        return self._ws.M, self._ws.nle, self._ws.g

    def tip_kinematics(self, q) -> np.ndarray:
        """The tip Jacobian at ``q`` (as :meth:`tip_jacobian`), the tip pose left in :meth:`tip_views`."""
        pin = _pinocchio()
        ws = self._ws
        return pin.computeFrameJacobian(ws.model, ws.data, q, ws.frame, pin.LOCAL_WORLD_ALIGNED)

    def kinematics_function(self):
        """:meth:`tip_kinematics` as a function of ``q`` with Pinocchio's arguments bound (for loops)."""
        pin = _pinocchio()
        ws = self._ws
        jacobian, model, data, frame, world = (pin.computeFrameJacobian, ws.model, ws.data, ws.frame,
                                               pin.LOCAL_WORLD_ALIGNED)
        return lambda q: jacobian(model, data, q, frame, world)

    def dynamics_function(self, gravity):
        """The plant's terms at ``gravity`` as a function of ``(q, q̇)`` (Pinocchio's arguments bound): one
        ``computeAllTerms``, returning ``J̇ q̇`` and leaving ``M`` and ``C q̇ + g`` in :meth:`dynamics_views`
        (the values of :meth:`terms`' ``Jdot_qdot``, ``M`` and ``C @ dq + g``)."""
        pin = _pinocchio()
        ws = self._ws
        all_terms, acceleration = pin.computeAllTerms, pin.getFrameClassicalAcceleration
        model, data, frame, world = ws.model, ws.data, ws.frame, pin.LOCAL_WORLD_ALIGNED

        def dynamics(q, dq):
            if ws.gravity_key is not gravity:
                self._set_gravity(gravity)
            all_terms(model, data, q, dq)
            return acceleration(model, data, frame, world).vector

        return dynamics

    def friction(self, dq) -> np.ndarray:
        return friction_law(self.viscous, self.coulomb, self.coulomb_velocity, dq)

    def kinetic_energy(self, q, dq) -> float:
        pin = _pinocchio()
        ws = self._ws
        return float(pin.computeKineticEnergy(ws.model, ws.data, np.asarray(q, float), np.asarray(dq, float)))

    def potential_energy(self, q, gravity) -> float:
        """``−Σ_k m_k gᵀ c_k`` over the links (world COM positions)."""
        pin = _pinocchio()
        ws = self._ws
        self._set_gravity(gravity)
        return float(pin.computePotentialEnergy(ws.model, ws.data, np.asarray(q, float)))


class ArmKinematicsError(KinematicsError):
    """A refusal of :func:`solve_tips`, with the index of the arm it concerns (``arm``)."""

    def __init__(self, message: str, arm: int) -> None:
        super().__init__(message)
        self.arm = arm


class TipSolver:
    """Inverse kinematics of several six-joint arms at once: tip ``i`` to ``(R_t[i], p_t[i])``.

    Each arm follows exactly the iteration of :func:`~coopmanip.model.interface.newton_inverse_kinematics`
    (the same points, tolerances, step limit and refusals), the arms in lockstep: per iterate one
    Pinocchio call per arm (``computeFrameJacobian``: the tip pose and Jacobian together) and one
    compiled call for every arm's error and Newton step
    (:func:`~coopmanip.model.chain_kernels.newton_advance`). A workspace (the arms' tip views,
    buffers), like the arms' own: not to be called from two threads at once.
    """

    def __init__(self, arms) -> None:
        for arm in arms:
            if arm.n != 6:
                raise UrdfError(
                    f"inverse kinematics of a tip pose (6 constraints) needs 6 joints, this arm has {arm.n} "
                    f"({list(arm.joints)}); for an arm that moves in the xy-plane use PlanarProjection(arm)"
                )
        self.arms = tuple(arms)
        m = self.m = len(self.arms)
        views = [arm.tip_views() for arm in self.arms]
        self._R, self._p = tuple(v[0] for v in views), tuple(v[1] for v in views)
        self._kinematics = tuple(arm.kinematics_function() for arm in self.arms)
        self._min_sigma = np.array([arm.ik_min_sigma for arm in self.arms], dtype=float)
        self._settings = NewtonSettings(max_step=IK_MAX_STEP, tolerance=IK_TOLERANCE, round_off=IK_ROUND_OFF,
                                        min_sigma=self._min_sigma)
        self._J_c = np.empty((m, 6, 6))
        self._cand = np.empty((m, 6))
        self._rows = tuple(self._cand[i] for i in range(m))  # views: each arm's candidate joints
        self._q, self._J = np.empty((m, 6)), np.empty((m, 6, 6))
        self._err, self._phase, self._low = np.empty(m), np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.bool_)
        self._all = tuple(range(m))

    def __call__(self, R_t, p_t, q_seed) -> tuple[np.ndarray, np.ndarray]:
        """``(q, J)``: the stacked joints (6m) and the tip Jacobians there (m × 6 × 6), from ``q_seed``.

        Raises :class:`ArmKinematicsError` (a :class:`KinematicsError`) naming the pose and the arm.
        """
        m, J_c, kinematics, rows = self.m, self._J_c, self._kinematics, self._rows
        cand, q, J, err, phase, low = self._cand, self._q, self._J, self._err, self._phase, self._low
        cand[...] = np.reshape(q_seed, (m, 6))
        phase.fill(IK_FIRST)
        it = NewtonIterate(cand=cand, q=q, J=J, err=err, phase=phase, low=low)
        active = self._all
        for k in range(IK_MAX_ITERATIONS + 1):
            for i in active:
                J_c[i] = kinematics[i](rows[i])
            status = newton_advance(R_t, p_t, self._R, self._p, J_c, it, self._settings, k == IK_MAX_ITERATIONS)
            if status > 0:
                break
            if status < 0:
                raise np.linalg.LinAlgError("Singular matrix")
            active = [i for i in range(m) if phase[i] != IK_DONE]
        if status == 2:
            self._refuse(R_t, p_t, J, err, low)
        return q.reshape(6 * m).copy(), J.copy()

    def _refuse(self, R_t, p_t, J, err, low) -> None:
        for i in range(self.m):
            if not err[i] <= IK_TOLERANCE:
                raise ArmKinematicsError(str(unreached_pose(transform(R_t[i], p_t[i]), err[i], IK_MAX_ITERATIONS)), i)
            if low[i]:  # the cheap test says maybe: the singular value decides
                sigma = np.linalg.svd(J[i], compute_uv=False)[-1]
                if sigma < self._min_sigma[i]:
                    raise ArmKinematicsError(
                        str(singular_pose(transform(R_t[i], p_t[i]), sigma, self._min_sigma[i])), i)


def _check_chain(parsed: ParsedUrdf, tip_frame: str, joints: tuple[str, ...], chain: list[int]) -> None:
    """Refuse, naming the field, named joints that are not the chain's, and on the chain: a joint neither
    revolute nor continuous, a zero axis, a mimic joint, limits lower > upper, a link the chain carries whose
    inertial no rigid body has or is beyond :data:`MAX_URDF_VALUE` (its joint's origin too), a joint that
    moves no mass."""
    pin = _pinocchio()
    full = parsed.model
    chain_names = [full.names[j] for j in chain]
    for name in joints:
        if not full.existJointName(name):
            fixed = full.existFrame(name, pin.FrameType.FIXED_JOINT)
            why = "a fixed joint (name only moving joints)" if fixed else "not a joint of the URDF"
            raise UrdfError(f"joints: {name!r} is {why}; the chain from the root to {tip_frame!r} has joints "
                            f"{chain_names}")
        if name not in chain_names:
            raise UrdfError(f"joints: {name!r} is not on the chain from the URDF root to tip_frame {tip_frame!r}; "
                            f"that chain has joints {chain_names}")
    elements = parsed.joints()
    for j, name in zip(chain, chain_names):
        kind = full.joints[j].shortname()
        if kind not in _REVOLUTE and kind not in _CONTINUOUS:
            what = _JOINT_KIND.get(kind, "")
            raise UrdfError(
                f"joints: {name!r} on the chain to {tip_frame!r} is {what + ' (' + kind + ')' if what else kind}, "
                "not revolute; the cooperative model needs revolute or continuous joints"
            )
        if not 0.999 < np.linalg.norm(_joint_axis(pin, full.joints[j])) < 1.001:
            raise UrdfError(f"urdf: joint {name!r}: its <axis xyz> is not a direction (zero, or not of unit length); "
                            "give the joint's rotation axis, e.g. xyz=\"0 0 1\"")
        element = elements.get(name)
        mimic = element.find("mimic") if element is not None else None
        if mimic is not None:
            raise UrdfError(f"urdf: joint {name!r} on the chain to {tip_frame!r} is a mimic joint (it follows "
                            f"{mimic.get('joint')!r}); coupled joints are not supported: remove its <mimic> or end "
                            "the arm before it")
        if kind in _REVOLUTE:
            q = full.idx_qs[j]
            lower, upper = full.lowerPositionLimit[q], full.upperPositionLimit[q]
            if lower > upper:
                raise UrdfError(f"urdf: joint {name!r}: <limit lower> {lower:g} is above upper {upper:g}; swap them")
    links = parsed.links()
    into = {el.find("child").get("link"): el for el in elements.values() if el.find("child") is not None}
    riding = [f.name for f in full.frames  # the links the chain carries (off-chain joints are locked)
              if f.type == pin.FrameType.BODY and f.parentJoint and chain[0] in full.supports[f.parentJoint]]
    for name in riding:
        problem = _inertial_problem(name, links[name].find("inertial") if name in links else None)
        if problem:
            raise UrdfError(f"urdf: {problem}")
        xyz = _origin(into[name]) if name in into else np.zeros(3)
        if np.abs(xyz).max() > MAX_URDF_VALUE:
            raise UrdfError(f"urdf: joint {into[name].get('name')!r}: its <origin xyz> {xyz.tolist()} is beyond "
                            f"±{MAX_URDF_VALUE:g} m; give lengths in metres")
    for j, name in zip(chain, chain_names):
        carried = [f.name for f in full.frames if f.type == pin.FrameType.BODY and f.parentJoint
                   and j in full.supports[f.parentJoint]]
        if all(_massless(links[c].find("inertial") if c in links else None) for c in carried):
            raise UrdfError(f"urdf: joint {name!r} moves no mass: the links it carries ({carried}) have no mass or "
                            "inertia (the joint-space inertia M(q) would be singular); give them their <inertial>")
    if joints and list(joints) != chain_names:
        left_out = [n for n in chain_names if n not in joints]
        hint = (f"; to hold {left_out[0]!r} fixed, lock it instead: locked = {{ {left_out[0]} = ANGLE }} (deg; m for "
                f"a prismatic joint)"
                if left_out and set(joints) <= set(chain_names) else "")
        raise UrdfError(f"joints: {list(joints)} must name every joint of the chain from the URDF root to "
                        f"{tip_frame!r}, root first: {chain_names}{hint}")


def _joint_axis(pin, jm) -> np.ndarray:
    """A revolute joint's axis (its motion subspace's angular part, joint axes), any Pinocchio joint model."""
    data = jm.createData()
    q = np.zeros(jm.nq)
    q[0] = 1.0 if jm.nq == 2 else 0.0  # (cos, sin) of zero for a continuous joint
    jm.calc(data, q)
    return np.reshape(np.array(data.S), (6, -1))[3:6, 0]


def _one_angle(model):
    """The model with each continuous joint (Pinocchio's unbounded revolute: nq = 2) a revolute joint of the
    same axis without position limits (nq = 1); bodies, frames, limits and rotor terms kept."""
    pin = _pinocchio()
    if not any(jm.shortname() in _CONTINUOUS for jm in model.joints):
        return model
    out = pin.Model()
    out.name = model.name
    out.gravity = model.gravity
    for j in range(1, model.njoints):
        jm = model.joints[j]
        kind = jm.shortname()
        q, v, nq, nv = jm.idx_q, jm.idx_v, jm.nq, jm.nv
        lower, upper = model.lowerPositionLimit[q: q + nq], model.upperPositionLimit[q: q + nq]
        if kind in _CONTINUOUS:
            new = _CONTINUOUS[kind]
            jm = (pin.JointModelRevoluteUnaligned(_joint_axis(pin, jm)) if new == "JointModelRevoluteUnaligned"
                  else getattr(pin, new)())
            lower, upper = np.full(1, -np.inf), np.full(1, np.inf)
        k = out.addJoint(int(model.parents[j]), jm, model.jointPlacements[j], model.names[j],
                         model.lowerEffortLimit[v: v + nv], model.upperEffortLimit[v: v + nv],
                         model.lowerVelocityLimit[v: v + nv], model.upperVelocityLimit[v: v + nv], lower, upper,
                         model.lowerDryFrictionLimit[v: v + nv], model.upperDryFrictionLimit[v: v + nv],
                         model.damping[v: v + nv])
        out.appendBodyToJoint(k, model.inertias[j], pin.SE3.Identity())
        vk = out.joints[k].idx_v
        for key in ("armature", "rotorInertia", "rotorGearRatio"):
            getattr(out, key)[vk: vk + nv] = getattr(model, key)[v: v + nv]
    for f in list(model.frames)[1:]:  # universe is the new model's own
        out.addFrame(pin.Frame(f), False)
    return out


def _build_workspace(arm: UrdfArm) -> _Workspace:
    """Parse the URDF, check the chain against ``tip_frame``, ``joints`` and ``locked``, lock the locked joints
    at their values and the joints off the chain at zero (Pinocchio's ``buildReducedModel``), place the base."""
    pin = _pinocchio()
    parsed = parse_urdf(arm.urdf)
    full = parsed.model
    tip, chain, fixed = _chain(parsed, arm.tip_frame, arm.joints, arm.locked)
    lock = [j for j in range(1, full.njoints) if j not in chain]
    reference = pin.neutral(full)
    for j, coordinates in fixed.items():
        reference[full.idx_qs[j]: full.idx_qs[j] + full.nqs[j]] = coordinates
    model = pin.buildReducedModel(full, lock, reference) if lock else full.copy()
    model = _one_angle(model)
    si = {j: float(np.arctan2(c[1], c[0])) if c.size == 2 else float(c[0]) for j, c in fixed.items()}
    base = pin.SE3(rotation_rpy(arm.base[3:]), np.asarray(arm.base[:3]))
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    model.gravity = pin.Motion(np.zeros(6))
    data = model.createData()
    name, kind = full.frames[tip].name, full.frames[tip].type
    if not model.existFrame(name, kind):  # the frame of a joint now locked: a fixed joint's frame
        kind = pin.FrameType.FIXED_JOINT
    frame = model.getFrameId(name, kind)
    tip = data.oMf[frame]  # views into Pinocchio's data, valid for its lifetime
    return _Workspace(model, data, frame, np.zeros(3), None, tip.rotation, tip.translation, data.M, data.nle, data.g,
                      locked=tuple((full.names[j], si[j]) for j in sorted(si)))


def _scaled(text: str, factor: float) -> str:
    return repr(float(text) * factor)


def scale_inertials(urdf: str, *, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> str:
    """The URDF text with every link's ``<mass>`` × ``mass_scale`` and ``<inertia>`` × ``inertia_scale``.

    COM positions are unchanged (the planar arms' parameter error scales masses and
    inertias the same way). The text before the ``<robot>`` element (declaration, source
    comments) and the comments inside it are kept, a comment recording the factors is
    added, and numbers are written in full precision.
    """
    for name, value in (("mass_scale", mass_scale), ("inertia_scale", inertia_scale)):
        if not (np.isfinite(value) and value > 0):
            raise UrdfError(f"{name}: must be a positive factor, got {value}")
    start = re.search(r"<robot[\s>]", urdf)
    prolog = urdf[: start.start()] if start else ""
    root = ET.fromstring(urdf, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    note = ET.Comment(f" parameter error applied by coopmanip: every link's mass x {mass_scale!r}, "
                      f"inertia tensor x {inertia_scale!r} ")
    note.tail = "\n  "
    root.insert(0, note)
    for inertial in root.iter("inertial"):
        mass = inertial.find("mass")
        if mass is not None:
            mass.set("value", _scaled(mass.get("value"), mass_scale))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if inertia.get(key) is not None:
                    inertia.set(key, _scaled(inertia.get(key), inertia_scale))
    return prolog + ET.tostring(root, encoding="unicode") + "\n"


def arm_record(arm: UrdfArm) -> dict:
    """The arm as plain data, the ``model.json`` arm entry of SPEC §5."""
    return {
        "urdf": arm.urdf,
        "tip_frame": arm.tip_frame,
        "joints": list(arm.joints),
        "base": list(arm.base),
        "passive": list(arm.passive),
        "viscous_friction": list(arm.viscous),
        "coulomb_friction": list(arm.coulomb),
        "coulomb_velocity": arm.coulomb_velocity,
        "q_home": np.degrees(arm.q_home).tolist(),  # deg, the scenario's unit: the start's branch
        "locked": arm.locked_coordinates,  # rad (revolute, continuous) or m (prismatic), root first
    }
