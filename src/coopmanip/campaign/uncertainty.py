"""Uncertainty model of a robustness campaign: what varies from sample to sample, and how.

The ``[uncertainty]`` table of a scenario (or :data:`DEFAULT_UNCERTAINTY`) gives one
distribution per uncertain quantity:

* ``{dist = "uniform", low, high}``;
* ``{dist = "normal", mean, std, low, high}``: a normal distribution truncated to
  ``[low, high]`` (both bounds required: physical factors must stay positive);
* ``{dist = "fixed", value}``: the same value in every sample.

Every distribution takes an optional ``per`` key: one draw for all (``"shared"``), one
per arm (``"arm"``), per link (``"link"``), per joint (``"joint"``) or per grasp
(``"grasp"``), where the quantity allows it (:data:`FIELDS`).

**What the values mean** (a choice, fixed here once):

* *Factors* multiply the base true system, i.e. the scenario's plant with its own
  parameter error and friction (``[plant]``): ``link_mass``, ``link_inertia``,
  ``object_mass``, ``object_inertia``, ``viscous``, ``coulomb``, ``disturbance_scale``.
  A factor of 1 is the scenario as written. Friction factors scale the scenario's
  friction, so a frictionless plant stays frictionless.
* *Offsets* are added: grasp offsets ``grasp_rx``, ``grasp_ry`` (m) and ``grasp_beta``
  (degrees, like every angle in a scenario file), and ``disturbance_phase`` (degrees)
  added to each joint's disturbance phase. Only the plant's grasps move; the
  controllers keep the nominal ones.
* *Standard deviations* replace the scenario's sensor noise: ``sensor_q`` (rad),
  ``sensor_dq`` (rad/s), ``sensor_h`` (N, N m).
* *Values* replace the scenario's ``[[faults]]`` entry (SPEC §7; the scenario must have
  one): ``fault_time`` (s), ``fault_delay`` (the detection delay, s) and ``fault_joint``
  (the failing joint, 1-based over all joints, arm 1's first, the draw rounded down:
  ``{dist = "uniform", low = 1, high = 7}`` draws each of six joints equally often).

**Reproducible draws.** Sample ``i`` of a campaign with seed ``s`` uses its own
generator ``numpy.random.default_rng([s, i])``: first its sensor-noise seed, then one
uniform number per *slot*, where every quantity owns a fixed block of slots (as many as
its finest ``per`` needs) whether it is uncertain or not. A sample's draw therefore
depends only on ``(s, i)`` and on its own distribution: never on the chunking, the
number of workers, or which other quantities are uncertain; two controllers run with
the same seed see identical plants (paired samples).

>>> spec = parse_uncertainty({"link_mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "per": "shared"}})
>>> table = draw(spec, 3, seed=7)
>>> table.column_names
['sample', 'noise_seed', 'link_mass']
>>> bool(draw(spec, 2, seed=7, start=1).column("link_mass").to_pylist() == table.column("link_mass").to_pylist()[1:])
True
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import re
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Mapping, NamedTuple, Sequence, Union

import numpy as np
import pyarrow as pa
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from coopmanip.model.system import CooperativeSystem, RigidObject
from coopmanip.plant import WindowedSineDisturbance

__all__ = [
    "clipped",
    "UncertaintyError",
    "Uniform",
    "Normal",
    "Fixed",
    "Distribution",
    "UncertaintySpec",
    "FieldInfo",
    "FIELDS",
    "DEFAULT_UNCERTAINTY",
    "SPATIAL_DEFAULT_UNCERTAINTY",
    "default_uncertainty",
    "JOINTS_PER_ARM",
    "parse_uncertainty",
    "apply_uncertainty_overrides",
    "columns",
    "draw",
    "Perturbed",
    "apply",
    "sensor_sigmas",
    "fault_values",
    "FAULT_FIELDS",
]

#: Joints per arm of the planar systems (3R arms; paper eq. 1 needs square J_i): the slot layout's
#: default. Spatial systems (six-joint arms, SPEC §5) pass ``joints=6``.
JOINTS_PER_ARM = 3


class UncertaintyError(ValueError):
    """An uncertainty table that cannot be used; one line per problem in ``lines``."""

    def __init__(self, lines: str | Sequence[str]):
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


# --- what can be uncertain ---------------------------------------------------------------------


@dataclass(frozen=True)
class FieldInfo:
    """One uncertain quantity: how its value acts, its unit, allowed ``per`` and values."""

    role: Literal["factor", "offset", "sigma", "value"]
    unit: str
    levels: tuple[str, ...]  # allowed ``per`` values, the first is the default
    minimum: float | None  # smallest allowed value of the support (None: −maximum)
    strict: bool  # minimum excluded (a factor must be > 0)
    doc: str
    #: largest allowed value of the support, and of a normal's |mean| and std: every number a distribution
    #: holds is bounded, so no draw overflows what it feeds (a joint index, a control step, a URDF mass)
    maximum: float = 1e3


_FACTOR = dict(role="factor", unit="factor", minimum=0.0, strict=True, maximum=1e3)
#: The quantities of ``[uncertainty]``, in slot order (do not reorder: it fixes the draws). The maxima are wide
#: for an uncertainty, each a bound no model needs to pass: a factor of 1000, a grasp 1 m off, a phase or an
#: angle of one turn each way, σ of one turn (rad), 1000 rad/s, 10⁴ N; a fault at most 10⁶ s in (beyond the
#: run it has no effect), joint 1000.
FIELDS: dict[str, FieldInfo] = {
    "link_mass": FieldInfo(levels=("link", "arm", "shared"), doc="arm link masses", **_FACTOR),
    "link_inertia": FieldInfo(levels=("link", "arm", "shared"), doc="arm link inertias about the COM", **_FACTOR),
    "object_mass": FieldInfo(levels=("shared",), doc="object mass", **_FACTOR),
    "object_inertia": FieldInfo(levels=("shared",), doc="object inertia", **_FACTOR),
    "viscous": FieldInfo(levels=("joint", "arm", "shared"), doc="viscous joint friction", **_FACTOR),
    "coulomb": FieldInfo(levels=("joint", "arm", "shared"), doc="Coulomb joint friction", **_FACTOR),
    "grasp_rx": FieldInfo("offset", "m", ("grasp", "shared"), None, False, "grasp point r_x, object frame", 1.0),
    "grasp_ry": FieldInfo("offset", "m", ("grasp", "shared"), None, False, "grasp point r_y, object frame", 1.0),
    "grasp_beta": FieldInfo("offset", "deg", ("grasp", "shared"), None, False, "grasp angle β", 360.0),
    "sensor_q": FieldInfo("sigma", "rad", ("shared",), 0.0, False, "encoder noise σ", 2 * np.pi),
    "sensor_dq": FieldInfo("sigma", "rad/s", ("shared",), 0.0, False, "joint-velocity noise σ", 1e3),
    "sensor_h": FieldInfo("sigma", "N, N m", ("shared",), 0.0, False, "wrench-sensor noise σ", 1e4),
    "disturbance_scale": FieldInfo(levels=("shared", "joint"), doc="disturbance amplitudes",
                                   **{**_FACTOR, "minimum": 0.0, "strict": False}),
    "disturbance_phase": FieldInfo("offset", "deg", ("joint", "shared"), None, False, "disturbance phases", 360.0),
    "fault_time": FieldInfo("value", "s", ("shared",), 0.0, False, "actuator fault time t_f", 1e6),
    "fault_delay": FieldInfo("value", "s", ("shared",), 0.0, False, "fault detection delay", 1e6),
    "fault_joint": FieldInfo("value", "joint", ("shared",), 1.0, False,
                             "failing joint, 1-based over all joints (arm 1's first), the draw rounded down", 1e3),
}

#: Quantities that replace the scenario's ``[[faults]]`` values (time, detection delay, joint).
FAULT_FIELDS = ("fault_time", "fault_delay", "fault_joint")

SENSOR_FIELDS = ("sensor_q", "sensor_dq", "sensor_h")


# --- distributions -----------------------------------------------------------------------------


class _Dist(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    per: Literal["shared", "arm", "link", "joint", "grasp"] | None = None

    def support(self) -> tuple[float, float]:
        raise NotImplementedError


def _finite(name: str, v: float) -> None:
    if not np.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v!r}")


class Uniform(_Dist):
    """Uniform on ``[low, high]`` (``low == high`` is a fixed value)."""

    dist: Literal["uniform"]
    low: float
    high: float

    @model_validator(mode="after")
    def _nonempty(self):
        _finite("low", self.low)
        _finite("high", self.high)
        if self.low > self.high:
            raise ValueError(f"empty support: low = {self.low:g} > high = {self.high:g}; need low ≤ high")
        return self

    def support(self) -> tuple[float, float]:
        return self.low, self.high


class Normal(_Dist):
    """Normal ``N(mean, std²)`` truncated to ``[low, high]`` (``std = 0``: the mean)."""

    dist: Literal["normal"]
    mean: float
    std: float
    low: float
    high: float

    @model_validator(mode="after")
    def _nonempty(self):
        for k in ("mean", "std", "low", "high"):
            _finite(k, getattr(self, k))
        if self.std < 0:
            raise ValueError(f"std: must be ≥ 0, got {self.std:g}")
        if self.low > self.high:
            raise ValueError(f"empty support: low = {self.low:g} > high = {self.high:g}; need low ≤ high")
        if self.std == 0 and not self.low <= self.mean <= self.high:
            raise ValueError(f"empty support: std = 0 puts every draw at mean = {self.mean:g}, "
                             f"outside [low, high] = [{self.low:g}, {self.high:g}]")
        return self

    def support(self) -> tuple[float, float]:
        return self.low, self.high


class Fixed(_Dist):
    """The same ``value`` in every sample."""

    dist: Literal["fixed"]
    value: float

    @model_validator(mode="after")
    def _ok(self):
        _finite("value", self.value)
        return self

    def support(self) -> tuple[float, float]:
        return self.value, self.value


Distribution = Annotated[Union[Uniform, Normal, Fixed], Field(discriminator="dist")]
_DIST_KINDS = {"uniform": Uniform, "normal": Normal, "fixed": Fixed}


class UncertaintySpec(BaseModel):
    """The ``[uncertainty]`` table: one optional distribution per quantity of :data:`FIELDS`."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    link_mass: Distribution | None = None
    link_inertia: Distribution | None = None
    object_mass: Distribution | None = None
    object_inertia: Distribution | None = None
    viscous: Distribution | None = None
    coulomb: Distribution | None = None
    grasp_rx: Distribution | None = None
    grasp_ry: Distribution | None = None
    grasp_beta: Distribution | None = None
    sensor_q: Distribution | None = None
    sensor_dq: Distribution | None = None
    sensor_h: Distribution | None = None
    disturbance_scale: Distribution | None = None
    disturbance_phase: Distribution | None = None
    fault_time: Distribution | None = None
    fault_delay: Distribution | None = None
    fault_joint: Distribution | None = None

    @model_validator(mode="after")
    def _ranges(self):
        errors = []
        for name, info in FIELDS.items():
            d = getattr(self, name)
            if d is None:
                continue
            if d.per is not None and d.per not in info.levels:
                errors.append(f"{name}.per: {d.per!r} is not allowed here; allowed: {', '.join(info.levels)}")
            errors.extend(_bounded(name, info, d))
        if errors:
            raise ValueError("\n".join(errors))
        return self

    def uncertain(self) -> list[str]:
        """Names of the quantities given a distribution, in slot order."""
        return [k for k in FIELDS if getattr(self, k) is not None]

    def level(self, name: str) -> str:
        d = getattr(self, name)
        return (d.per if d is not None and d.per is not None else FIELDS[name].levels[0])


def _bounded(name: str, info: FieldInfo, d) -> list[str]:
    """The problems of distribution ``d`` of quantity ``name`` against its range (:class:`FieldInfo`): the support
    within ``[minimum, maximum]`` (``[−maximum, maximum]`` for an offset), a normal's |mean| and std within
    ``maximum``; one line per key, naming it."""
    lo_key, hi_key = ("value", "value") if isinstance(d, Fixed) else ("low", "high")
    lo, hi = d.support()
    minimum = -info.maximum if info.minimum is None else info.minimum
    what = f"a {info.role} ({info.doc}, {info.unit})"
    out = []
    if lo <= minimum if info.strict else lo < minimum:
        out.append(f"{name}.{lo_key}: {lo:g} is out of range; {what} must be {'>' if info.strict else '≥'} "
                   f"{minimum:g}")
    if hi > info.maximum:
        out.append(f"{name}.{hi_key}: {hi:g} is out of range; {what} must be ≤ {info.maximum:g}")
    if isinstance(d, Normal):
        if abs(d.mean) > info.maximum:
            out.append(f"{name}.mean: {d.mean:g} is out of range; the mean of {what} must be within "
                       f"±{info.maximum:g}")
        if d.std > info.maximum:
            out.append(f"{name}.std: {d.std:g} is out of range; the std of {what} must be ≤ {info.maximum:g}")
    return out


#: Used when a scenario has no ``[uncertainty]`` table (an assumption, stated once here):
#: arm links ±20 % each, object ±50 %, friction ±50 % per joint (the plant's; the
#: friction level is a calibration, SPEC §1, §6, and the controller's compensation
#: keeps its estimate), grasps ±2 mm and ±2°, disturbance amplitude ×[0.5, 2] and
#: phases anywhere. Sensor noise stays the scenario's.
DEFAULT_UNCERTAINTY: dict[str, dict[str, Any]] = {
    "link_mass": {"dist": "uniform", "low": 0.8, "high": 1.2, "per": "link"},
    "link_inertia": {"dist": "uniform", "low": 0.8, "high": 1.2, "per": "link"},
    "object_mass": {"dist": "uniform", "low": 0.5, "high": 1.5},
    "object_inertia": {"dist": "uniform", "low": 0.5, "high": 1.5},
    "viscous": {"dist": "uniform", "low": 0.5, "high": 1.5, "per": "joint"},
    "coulomb": {"dist": "uniform", "low": 0.5, "high": 1.5, "per": "joint"},
    "grasp_rx": {"dist": "uniform", "low": -0.002, "high": 0.002, "per": "grasp"},
    "grasp_ry": {"dist": "uniform", "low": -0.002, "high": 0.002, "per": "grasp"},
    "grasp_beta": {"dist": "uniform", "low": -2.0, "high": 2.0, "per": "grasp"},
    "disturbance_scale": {"dist": "uniform", "low": 0.5, "high": 2.0},
    "disturbance_phase": {"dist": "uniform", "low": -180.0, "high": 180.0, "per": "joint"},
}


#: The default of a spatial system (arms from URDF): :data:`DEFAULT_UNCERTAINTY` without the planar
#: grasp offsets (r_x, r_y, β), which a spatial system does not have.
SPATIAL_DEFAULT_UNCERTAINTY: dict[str, dict[str, Any]] = {
    k: v for k, v in DEFAULT_UNCERTAINTY.items() if k not in ("grasp_rx", "grasp_ry", "grasp_beta")
}


def default_uncertainty(spatial: bool) -> dict[str, dict[str, Any]]:
    """The table used when a scenario has none: :data:`SPATIAL_DEFAULT_UNCERTAINTY` or :data:`DEFAULT_UNCERTAINTY`."""
    return SPATIAL_DEFAULT_UNCERTAINTY if spatial else DEFAULT_UNCERTAINTY


# --- parsing -----------------------------------------------------------------------------------


def _format_errors(err: ValidationError, source: str) -> list[str]:
    lines = []
    for e in err.errors(include_url=False):
        loc = [str(x) for x in e["loc"] if x not in _DIST_KINDS]  # drop the union tag
        path = ".".join([source, *loc])
        msg = e["msg"].removeprefix("Value error, ").replace("Input should be", "must be")
        kind = e["type"]
        if kind == "extra_forbidden":
            parent = loc[:-1]
            if not parent:
                allowed = ", ".join(FIELDS)
            else:
                d = e["loc"][1] if len(e["loc"]) > 1 else None
                model = _DIST_KINDS.get(d)
                allowed = ", ".join(model.model_fields) if model else "dist"
            lines.append(f"{path}: unknown key; allowed keys: {allowed}")
        elif kind == "missing":
            lines.append(f"{path}: required, missing")
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            got = e.get("ctx", {}).get("tag")
            lines.append(f"{path}.dist: {'got ' + _short(got) if got is not None else 'missing'}; "
                         f"allowed: {', '.join(map(repr, _DIST_KINDS))}")
        elif kind == "model_type" or kind == "model_attributes_type":
            lines.append(f"{path}: expected a table such as {{dist = \"uniform\", low = 0.9, high = 1.1}}, "
                         f"got {_short(e.get('input'))}")
        elif kind == "value_error":
            head, sep, rest = msg.partition(": ")
            if not loc:  # the table's own check: one line per quantity, each naming its key
                lines.extend(f"{source}.{line}" for line in msg.splitlines())
            elif sep and head in {"std", "mean", "low", "high", "value", "per"}:
                lines.append(f"{path}.{head}: {rest}")  # the validator named the key
            else:
                lines.append(f"{path}: {msg}")
        else:
            lines.append(f"{path}: {msg}, got {_short(e.get('input'))}")
    return [_cut(line) for line in lines]


#: The longest line of an uncertainty error (a value pasted by mistake is cut, not printed whole).
MAX_LINE = 300


def clipped(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, its end marked by "…" (a user's value in an error line)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _short(value: Any, limit: int = 60) -> str:
    """``repr`` of a user's value, cut to ``limit`` characters."""
    return clipped(repr(value), limit)


def _cut(line: str) -> str:
    return clipped(line, MAX_LINE)


def parse_uncertainty(data: Mapping[str, Any] | None, *, source: str = "uncertainty",
                      default: Mapping[str, Any] | None = None) -> UncertaintySpec:
    """Validate an ``[uncertainty]`` table; :class:`UncertaintyError` (one line per problem).

    ``None`` gives ``default`` (:data:`DEFAULT_UNCERTAINTY` unless given); an empty table gives no
    uncertainty.
    """
    if data is None:
        data = DEFAULT_UNCERTAINTY if default is None else default
    if not isinstance(data, Mapping):
        raise UncertaintyError(f"{source}: expected a table, got {_short(data)}")
    try:
        return UncertaintySpec.model_validate(dict(data))
    except ValidationError as err:
        raise UncertaintyError(_format_errors(err, source)) from None


def _parse_value(key: str, text: str):
    from coopmanip.experiments.scenario_overrides import toml_value

    try:
        return toml_value(text)
    except ValueError:  # an integer literal beyond Python's conversion limit (4300 digits)
        raise UncertaintyError(f"--set {key}: {text.strip()[:12]}… has more digits than any number of a "
                               "distribution") from None


def apply_uncertainty_overrides(data: Mapping[str, Any] | None, overrides: Sequence[str]) -> dict:
    """Apply dotted ``uncertainty.KEY[.SUB]=VALUE`` overrides (TOML literals) to a table.

    ``uncertainty.link_mass={dist="uniform", low=0.9, high=1.1}`` sets a whole
    distribution, ``uncertainty.link_mass.high=1.2`` one of its keys (a new ``dist`` starts
    that distribution afresh), ``uncertainty.coulomb="none"`` removes one. The
    ``uncertainty.`` prefix is optional.
    """
    out = copy.deepcopy(dict(DEFAULT_UNCERTAINTY if data is None else data))
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = key.strip().removeprefix("uncertainty.").split(".")
        if not sep or not all(parts) or len(parts) > 2:
            raise UncertaintyError(f"--set {_short(item)}: expected uncertainty.QUANTITY=TABLE or "
                                   f"uncertainty.QUANTITY.KEY=VALUE")
        name = parts[0]
        if name not in FIELDS:
            raise UncertaintyError(f"--set {_short(key.strip())[1:-1]}: unknown quantity {_short(name)}; allowed: "
                                   f"{', '.join(FIELDS)}")
        value = _parse_value(key.strip(), text)
        if len(parts) == 1:
            if value == "none":
                out.pop(name, None)
            else:
                out[name] = value
            continue
        sub = parts[1]
        table = out.get(name)
        table = dict(table) if isinstance(table, Mapping) else {}
        if sub == "dist" and table.get("dist") != value:
            table = {"per": table["per"]} if "per" in table else {}
        table[sub] = value
        out[name] = table
    return out


# --- slot layout and draws ----------------------------------------------------------------------


def _level_size(level: str, arms: int, joints: int = JOINTS_PER_ARM) -> int:
    return {"shared": 1, "arm": arms, "link": arms * joints, "joint": arms * joints, "grasp": arms}[level]


def _slots(arms: int, joints: int = JOINTS_PER_ARM) -> dict[str, tuple[int, int]]:
    """``{quantity: (first slot, number of slots)}``: the finest level each quantity allows."""
    out, start = {}, 0
    for name, info in FIELDS.items():
        n = max(_level_size(lv, arms, joints) for lv in info.levels)
        out[name] = (start, n)
        start += n
    return out


def _labels(level: str, arms: int, joints: int = JOINTS_PER_ARM) -> list[str]:
    if level == "shared":
        return [""]
    if level in ("arm", "grasp"):
        prefix = "a" if level == "arm" else "g"
        return [f"_{prefix}{i + 1}" for i in range(arms)]
    return [f"_a{i + 1}{'l' if level == 'link' else 'j'}{j + 1}" for i in range(arms) for j in range(joints)]


def columns(spec: UncertaintySpec, *, arms: int = 2, joints: int = JOINTS_PER_ARM) -> list[str]:
    """Names of the drawn-parameter columns of :func:`draw`, e.g. ``link_mass_a1l2``."""
    return [name + lab for name in spec.uncertain() for lab in _labels(spec.level(name), arms, joints)]


def _transform(d, u: np.ndarray) -> np.ndarray:
    """Map uniforms ``u ∈ [0, 1)`` through the inverse CDF of ``d``."""
    if isinstance(d, Fixed):
        return np.full(u.shape, d.value)
    if isinstance(d, Uniform):
        return d.low + (d.high - d.low) * u
    if d.std == 0 or d.low == d.high:
        return np.full(u.shape, min(max(d.mean, d.low), d.high) if d.std == 0 else d.low)
    a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std
    from scipy.stats import truncnorm  # here: scipy.stats takes about a second to import

    return np.clip(truncnorm.ppf(u, a, b, loc=d.mean, scale=d.std), d.low, d.high)


def draw(spec: UncertaintySpec, n: int, seed: int, start: int = 0, *, arms: int = 2,
         joints: int = JOINTS_PER_ARM) -> pa.Table:
    """Samples ``start … start + n − 1`` of the campaign ``seed`` as a table.

    Columns: ``sample`` (int64), ``noise_seed`` (the sensor-noise seed, int64 < 2³²) and
    one float64 column per drawn value (:func:`columns`). Sample ``i`` depends only on
    ``(seed, i)`` (module docstring). ``joints``: joints per arm (3 planar, 6 spatial), which
    sizes the per-link and per-joint slots.
    """
    n, start, seed = int(n), int(start), int(seed)
    if n < 0 or start < 0:
        raise UncertaintyError(f"draw: need n ≥ 0 and start ≥ 0, got n = {n}, start = {start}")
    if seed < 0:
        raise UncertaintyError(f"seed: must be ≥ 0, got {seed}")
    slots = _slots(arms, joints)
    total = sum(k for _, k in slots.values())
    U = np.empty((n, total))
    noise_seed = np.empty(n, dtype=np.int64)
    for r in range(n):
        rng = np.random.default_rng([seed, start + r])
        noise_seed[r] = rng.integers(0, 2**32, dtype=np.int64)
        U[r] = rng.random(total)
    data: dict[str, Any] = {"sample": np.arange(start, start + n, dtype=np.int64), "noise_seed": noise_seed}
    for name in spec.uncertain():
        first, _ = slots[name]
        labels = _labels(spec.level(name), arms, joints)
        values = _transform(getattr(spec, name), U[:, first: first + len(labels)])
        for j, lab in enumerate(labels):
            data[name + lab] = values[:, j].astype(np.float64)
    return pa.table(data)


# --- applying one draw --------------------------------------------------------------------------


class Perturbed(NamedTuple):
    """The true system and the disturbance of one sample."""

    system: CooperativeSystem
    disturbance: WindowedSineDisturbance


@functools.lru_cache(maxsize=64)
def _groups(keys: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """``{quantity: its columns in arm/link order}`` for the columns of a row."""
    out = {}
    for name in FIELDS:
        if name in keys:
            out[name] = (name,)
        else:
            per = [k for k in keys if k.startswith(name + "_")]
            if per:
                out[name] = tuple(sorted(per, key=_label_order))
    return out


def _values(row: Mapping[str, Any], name: str, n: int) -> np.ndarray | None:
    """The drawn values of ``name`` broadcast to ``n`` entries (per arm → per joint), or None."""
    cols = _groups(tuple(row)).get(name)
    if cols is None:
        return None
    if cols == (name,):
        return np.full(n, float(row[name]))
    v = np.array([float(row[k]) for k in cols])
    if v.size == n:
        return v
    if n % v.size == 0:  # per arm (or per grasp) → per joint of that arm
        return np.repeat(v, n // v.size)
    raise UncertaintyError(f"{name}: {v.size} drawn values do not fit {n} entries")


def _label_order(key: str) -> tuple[int, ...]:
    """``link_mass_a2l3`` → (2, 3): arm, then link or joint."""
    return tuple(int(d) for d in re.findall(r"\d+", key.rsplit("_", 1)[-1]))


def apply(row: Mapping[str, Any], base_system: CooperativeSystem,
          base_disturbance: WindowedSineDisturbance) -> Perturbed:
    """The true system and disturbance of one drawn sample (a row of :func:`draw`).

    Factors multiply the base values, offsets add to them (angles in degrees), see the
    module docstring; sensor σ are read by :func:`sensor_sigmas`.
    """
    m, nq = base_system.m, base_system.n_q
    per_link = {k: _values(row, k, nq) for k in ("link_mass", "link_inertia", "viscous", "coulomb")}
    arms = []
    for arm, sl in zip(base_system.arms, base_system.slices):
        changes = {}
        for key, attr in (("link_mass", "masses"), ("link_inertia", "inertias"), ("viscous", "viscous"),
                          ("coulomb", "coulomb")):
            f = per_link[key]
            if f is not None:
                changes[attr] = tuple(np.asarray(getattr(arm, attr)) * f[sl])
        arms.append(dataclasses.replace(arm, **changes) if changes else arm)
    obj = base_system.obj
    om, oi = _values(row, "object_mass", 1), _values(row, "object_inertia", 1)
    grasps = np.array(obj.grasps, dtype=float)
    for col, key in enumerate(("grasp_rx", "grasp_ry", "grasp_beta")):
        d = _values(row, key, m)
        if d is not None:
            grasps[:, col] += np.radians(d) if key == "grasp_beta" else d
    obj = RigidObject(obj.mass * (1.0 if om is None else om[0]), obj.inertia * (1.0 if oi is None else oi[0]),
                      tuple(map(tuple, grasps)))
    system = CooperativeSystem(arms=tuple(arms), obj=obj, gravity=base_system.gravity, elbows=base_system.elbows)
    dist = base_disturbance
    scale, phase = _values(row, "disturbance_scale", nq), _values(row, "disturbance_phase", nq)
    if scale is not None or phase is not None:
        amp = np.asarray(dist.amplitude) * (1.0 if scale is None else scale)
        ph = np.asarray(dist.phase) + (0.0 if phase is None else np.radians(phase))
        dist = WindowedSineDisturbance(tuple(amp), dist.frequency, tuple(ph), dist.center, dist.width)
    return Perturbed(system, dist)


def fault_values(row: Mapping[str, Any], base: tuple[float, float, int]) -> tuple[float, float, int]:
    """``(t_f, t_detect, joint)`` of one sample (joint 0-based over the stacked joints): the drawn
    values, else the scenario's ``base``."""
    t_f = float(row["fault_time"]) if "fault_time" in row else float(base[0])
    delay = float(row["fault_delay"]) if "fault_delay" in row else float(base[1])
    joint = int(np.floor(row["fault_joint"])) - 1 if "fault_joint" in row else int(base[2])
    return t_f, delay, joint


def sensor_sigmas(row: Mapping[str, Any], base: tuple[float, float, float]) -> tuple[float, float, float]:
    """``(σ_q, σ_dq, σ_h)`` of one sample: the drawn ones, else the scenario's ``base``."""
    return tuple(float(row[k]) if k in row else float(b) for k, b in zip(SENSOR_FIELDS, base))
