"""The ``[system]`` table of a scenario: a preset, or explicit arms (planar or from URDF) and the object."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from coopmanip.experiments.scenario_values import Inertia, Pose, _Spec, _set
from coopmanip.model.interface import SystemError_
from coopmanip.model.objects import box_inertia, check_grasp_points, check_rigid_body_inertia
from coopmanip.model.system import DEFAULT_GRAVITY, check_arm_joints, check_elbows, check_grasp_count
from coopmanip.model.uarm2 import UARM2_JOINTS_PER_ARM, UNDERACTUATED_JOINT
from coopmanip.model.ur5e import UR5E_HOME, UR5E_JOINTS, UR5E_TIP

#: Bundled robots: what an arm table with ``urdf = NAME`` takes by default (tip frame, joint names
#: root first, IK seed in degrees: the branch of :data:`coopmanip.model.ur5e.UR5E_HOME`; ``None``: the
#: start the build chooses, SPEC §8). ``"panda"``: the seven-joint Franka Panda to its flange, a redundant arm.
BUNDLED_ARMS: dict[str, tuple[str, tuple[str, ...], tuple[float, ...] | None]] = {
    "ur5e": (UR5E_TIP, UR5E_JOINTS, tuple(math.degrees(a) for a in UR5E_HOME)),
    "panda": ("panda_link8", tuple(f"panda_joint{k}" for k in range(1, 8)), None),
}
_PLANAR_ARM_KEYS = ("lengths", "masses", "com", "inertias")
_URDF_ARM_KEYS = ("tip_frame", "joints", "q_home", "locked")


def _urdf_chain(urdf: str, tip_frame: str, joints=(), locked=None) -> tuple[str, ...]:
    """The moving joints from the root of a bundled robot's or a file's URDF to ``tip_frame``, root first
    (:func:`coopmanip.model.urdf.chain_joints`, ``joints`` checked against them when given); the file's
    refusals as a ``ValueError`` naming the field."""
    from coopmanip.model.urdf import UrdfError, chain_joints, parse_urdf, read_urdf
    from coopmanip.robots import bundled_urdf

    try:
        text = bundled_urdf(urdf) if urdf in BUNDLED_ARMS else read_urdf(urdf)
        return chain_joints(parse_urdf(text), tip_frame, joints or (), locked)
    except UrdfError as err:
        raise ValueError(str(err).splitlines()[0]) from None


class ArmSpec(_Spec):
    """One arm: planar, or a serial chain from URDF (SPEC §5).

    Planar: ``lengths`` (m), ``masses`` (kg), ``com`` (m), ``inertias`` (kg m²) per link,
    ``base = [x m, y m, θ deg]``. From URDF: ``urdf`` (a path, relative to the scenario
    file, or a bundled robot: ``"ur5e"``), ``tip_frame`` (the frame whose origin is the
    grasp point), ``joints`` (the revolute or continuous joints from the URDF root to the tip,
    root first; by default every moving joint of that chain), ``base = [x, y, z m, roll, pitch, yaw deg]`` (the URDF root in the world),
    ``q_home`` (deg; the inverse kinematics' seed, which picks the branch; within the URDF's
    position limits; left out, the build chooses it: :func:`coopmanip.experiments.build.choose_q_home`).
    ``locked = { name = value }``: joints of that chain held fixed (deg; m for a prismatic joint), the arm the
    chain that remains (:class:`coopmanip.model.urdf.UrdfArm`); ``joints``, ``q_home`` and ``passive`` then
    name the joints that move. A bundled robot supplies ``tip_frame``, ``joints`` and ``q_home``. Both:
    ``passive`` flags, one per joint.
    """

    urdf: str | None = Field(None, min_length=1)
    tip_frame: str | None = Field(None, min_length=1)
    joints: list[str] | None = None
    base: list[float] | None = None
    q_home: list[float] | None = None
    locked: dict[str, float] | None = None
    lengths: list[Annotated[float, Field(gt=0)]] | None = None
    masses: list[Annotated[float, Field(ge=0)]] | None = None
    com: list[float] | None = None
    inertias: list[Annotated[float, Field(ge=0)]] | None = None
    passive: list[bool] | None = None

    @model_validator(mode="after")
    def _kind(self):
        return self._urdf_arm() if self.urdf is not None else self._planar_arm()

    def _planar_arm(self):
        for key in _URDF_ARM_KEYS:
            if getattr(self, key) is not None:
                raise ValueError(f"{key}: only for an arm from URDF (give urdf); a planar arm has lengths, masses, "
                                 "com, inertias")
        for key in _PLANAR_ARM_KEYS:
            if getattr(self, key) is None:
                raise ValueError(f"{key}: required for a planar arm (or give urdf = a URDF file or 'ur5e')")
        n = len(self.lengths)
        if n == 0:
            raise ValueError("lengths: empty; give one length (m) per link")
        for name in ("masses", "com", "inertias") + (("passive",) if self.passive is not None else ()):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: {len(getattr(self, name))} values for the {n} links of lengths; give one "
                                 "per link")
        base = (0.0, 0.0, 0.0) if self.base is None else tuple(self.base)
        if len(base) != 3:
            raise ValueError(f"base: a planar arm's base is [x m, y m, θ deg], got {len(base)} numbers")
        _set(self, base=list(base))
        return self

    def _urdf_arm(self):
        for key in _PLANAR_ARM_KEYS:
            if getattr(self, key) is not None:
                raise ValueError(f"{key}: an arm from URDF (urdf = {self.urdf!r}) takes its links from the URDF; "
                                 f"remove {', '.join(_PLANAR_ARM_KEYS)}, or urdf for a planar arm")
        if self.joints is not None and not self.joints:
            raise ValueError("joints: empty; name the revolute joints from the URDF root to tip_frame, root first, or "
                             "leave joints out for every moving joint of that chain")
        bundled = BUNDLED_ARMS.get(self.urdf)
        if bundled is None:
            if not Path(self.urdf).expanduser().is_symlink() and not Path(self.urdf).expanduser().exists():
                raise ValueError(f"urdf: no such file {self.urdf!r}; give a path relative to the scenario file, or a "
                                 f"bundled robot: {', '.join(BUNDLED_ARMS)}")
            if self.tip_frame is None:
                raise ValueError("tip_frame: required for an arm from a URDF file (the frame whose origin is the "
                                 "grasp point)")
            _set(self, joints=list(_urdf_chain(self.urdf, self.tip_frame, self.joints, self.locked)))  # read, checked
        else:
            tip, joints, home = bundled
            same_chain = self.tip_frame in (None, tip) and self.joints in (None, list(joints)) and not self.locked
            if not same_chain:  # another tip, other joints or locks: the bundled URDF's chain, checked
                joints = _urdf_chain(self.urdf, self.tip_frame or tip, self.joints, self.locked)
            _set(self, tip_frame=self.tip_frame or tip, joints=list(joints),
                 q_home=self.q_home if self.q_home is not None or not same_chain or home is None else list(home))
        n = len(self.joints)
        for name in ("q_home", "passive"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise ValueError(f"{name}: {len(v)} values for {n} joints ({', '.join(self.joints)}); "
                                 "give one per joint")
        base = (0.0,) * 6 if self.base is None else tuple(self.base)
        if len(base) != 6:
            raise ValueError(f"base: an arm from URDF has its base at [x, y, z m, roll, pitch, yaw deg], got "
                             f"{len(base)} numbers")
        _set(self, base=list(base))
        return self

    @property
    def n_joints(self) -> int:
        return len(self.joints) if self.urdf is not None else len(self.lengths)


class ObjectSpec(_Spec):
    """The held object: mass (kg), inertia about its COM, and one grasp per arm.

    Planar: ``inertia`` a number (kg m²), grasps ``[r_x m, r_y m, β deg]``. Spatial (arms from
    URDF): ``inertia`` a 3×3 list (kg m², about the COM, object axes; a number means that
    number × I₃) or ``size = [a, b, c]`` (m) of a uniform box, inertia ``m/12 · diag(b² + c²,
    a² + c², a² + b²)``; grasps ``[x, y, z m, roll, pitch, yaw deg]``, the pose of the arm's
    tip frame in the object frame (SPEC §5).
    """

    mass: float = Field(gt=0)
    inertia: Inertia = None
    size: Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)] | None = None
    grasps: list[Pose]

    @model_validator(mode="after")
    def _inertia_or_size(self):
        if self.inertia is not None and self.size is not None:
            raise ValueError("inertia: give the inertia or a box size, not both")
        if self.inertia is None and self.size is None:
            raise ValueError("inertia: required (kg m² about the COM), or size = [a, b, c] (m) for a uniform box")
        if isinstance(self.inertia, float) and not self.inertia > 0:
            raise ValueError(f"inertia: must be > 0, got {self.inertia!r}")
        if self.size is not None and not min(self.inertia_tensor()[i][i] for i in range(3)) > 0:
            raise ValueError(f"size: a uniform box of {self.size} m and {self.mass:g} kg has a zero moment of inertia "
                             "(m/12 (b² + c²) underflows); give a larger box or mass")
        try:
            if isinstance(self.inertia, tuple):
                check_rigid_body_inertia(self.inertia)
            if len({len(g) for g in self.grasps}) == 1:  # (grasps of mixed sizes: refused by the system's check)
                check_grasp_points([g[:3] if len(g) == 6 else g[:2] for g in self.grasps])
        except SystemError_ as err:
            raise ValueError(str(err)) from None
        if self.size is not None and all(len(g) == 6 for g in self.grasps):
            self._grasps_on_the_box()
        return self

    def _grasps_on_the_box(self) -> None:
        """Every grasp point of a box (``size``) lies on or inside it: ``|r_k| ≤ size_k / 2`` on each axis
        (a relative 1e-9 for the round-off of a point written on a face)."""
        half = [0.5 * v for v in self.size]
        for i, g in enumerate(self.grasps):
            for k, axis in enumerate("xyz"):
                if abs(g[k]) > half[k] * (1 + 1e-9):
                    raise ValueError(
                        f"grasps[{i}]: its point {axis} = {g[k]:g} m is outside the {self.size[0]:g} × "
                        f"{self.size[1]:g} × {self.size[2]:g} m box (|{axis}| ≤ {half[k]:g} m, the COM at the "
                        f"centre); put the grasp on the box, or give its size")

    def inertia_tensor(self) -> tuple[tuple[float, ...], ...]:
        """The 3×3 inertia about the COM (kg m², object axes) of a spatial object."""
        if self.size is not None:
            return tuple(tuple(float(v) for v in row) for row in box_inertia(self.mass, self.size))
        if isinstance(self.inertia, float):
            return tuple(tuple(self.inertia if i == j else 0.0 for j in range(3)) for i in range(3))
        return self.inertia


class SystemSpec(_Spec):
    """The cooperative system: a preset or explicit arms, and which joints are passive.

    ``gravity`` (m/s², world axes): 2 components in the plane (default [0, 0], SPEC §1),
    3 with arms from URDF (default [0, 0, −9.81], SPEC §5).
    """

    preset: Literal["uarm2"] | None = None
    underactuated: bool = False
    passive: list[Annotated[list[int], Field(min_length=2, max_length=2)]] = []
    arms: list[ArmSpec] | None = None
    object: ObjectSpec | None = None
    elbows: list[Literal[1, -1]] | None = None
    gravity: list[float] | None = None

    @model_validator(mode="after")
    def _preset_or_arms(self):
        if self.arms is not None and self.preset is not None:
            raise ValueError("preset: give either preset or explicit arms, not both")
        if self.arms is None:
            if self.object is not None or self.elbows is not None:
                raise ValueError("object: object and elbows go with explicit arms; the preset defines its own")
            _set(self, preset=self.preset or "uarm2")
        else:
            if not self.arms:
                raise ValueError("arms: give at least one [[system.arms]] table")
            kinds = [a.urdf is not None for a in self.arms]
            if any(k != kinds[0] for k in kinds):
                i = kinds.index(not kinds[0])
                raise ValueError(f"arms[{i}].urdf: every arm is planar or every arm is from URDF; arms[0] is "
                                 f"{'from URDF' if kinds[0] else 'planar'}, arms[{i}] is not")
            if self.object is None:
                raise ValueError("object: explicit arms need a [system.object] table")
            if self.elbows is not None and self.spatial:
                raise ValueError("elbows: only for planar arms; the branch of an arm from URDF is set by its q_home")
            try:  # the cooperative system's rules (coopmanip.model.system)
                if not self.spatial:  # (arms from URDF: their chain is checked by the build, naming joints)
                    for i, arm in enumerate(self.arms):
                        check_arm_joints(i, arm.n_joints, self.n, analytic=True)
                check_grasp_count(len(self.object.grasps), len(self.arms))
                if self.elbows is not None:
                    check_elbows(self.elbows, len(self.arms))
            except SystemError_ as err:
                raise ValueError(str(err)) from None
            self._object_matches()
        gravity = tuple(DEFAULT_GRAVITY[self.n]) if self.gravity is None else tuple(self.gravity)
        if len(gravity) != len(DEFAULT_GRAVITY[self.n]):
            what = "[g_x, g_y] in the plane" if self.n == 3 else "[g_x, g_y, g_z] for arms from URDF"
            raise ValueError(f"gravity: expected {what} (m/s²), got {len(gravity)} numbers")
        _set(self, gravity=list(gravity))
        joints = self.joints_per_arm
        for arm, joint in self.passive:
            if not 1 <= arm <= len(joints) or not 1 <= joint <= joints[arm - 1]:
                raise ValueError(
                    f"passive: [{arm}, {joint}] is not a joint; arms are 1..{len(joints)}, "
                    f"joints 1..{max(joints)} (1-based [arm, joint] pairs)"
                )
        return self

    def _object_matches(self) -> None:
        o, size = self.object, self.n
        for i, g in enumerate(o.grasps):
            if len(g) != size:
                what = ("[x, y, z m, roll, pitch, yaw deg] (arms from URDF)" if self.spatial
                        else "[r_x m, r_y m, β deg] (planar arms)")
                raise ValueError(f"object.grasps[{i}]: expected {size} numbers {what}, got {len(g)}")
        if not self.spatial:
            if o.size is not None:
                raise ValueError("object.size: only for a spatial object (arms from URDF); give inertia (kg m²)")
            if not isinstance(o.inertia, float):
                raise ValueError("object.inertia: a planar object's inertia is one number (kg m² about the COM)")

    @property
    def spatial(self) -> bool:
        """Arms from URDF: a spatial system (n = 6)."""
        return self.arms is not None and self.arms[0].urdf is not None

    @property
    def n(self) -> int:
        """The object's degrees of freedom: 3 in the plane, 6 in space."""
        return 6 if self.spatial else 3

    @property
    def joints_per_arm(self) -> list[int]:
        return list(UARM2_JOINTS_PER_ARM) if self.arms is None else [a.n_joints for a in self.arms]

    @property
    def n_q(self) -> int:
        return sum(self.joints_per_arm)

    @property
    def passive_mask(self) -> list[bool]:
        """Passive flags over the stacked joints, arm 1's first."""
        mask: list[bool] = []
        for i, n in enumerate(self.joints_per_arm):
            own = self.arms[i].passive if self.arms is not None and self.arms[i].passive else [False] * n
            mask += [bool(own[j]) or [i + 1, j + 1] in self.passive
                     or (self.underactuated and (i, j) == UNDERACTUATED_JOINT) for j in range(n)]
        return mask
