"""Scenario values: the number rules and value types every scenario table shares.

Every number is finite and within ±:data:`MAX_MAGNITUDE` unless its field narrows that
range; each value type (a number or one per joint, a pose, a design weight, …) refuses a
wrong value with one message that says what is allowed. :class:`_Spec` is the base of every
table: unknown keys refused, no coercion, frozen (:mod:`coopmanip.experiments.scenario`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, field_validator, model_validator

#: The default range of every number in a scenario: finite and ``|v| ≤ MAX_MAGNITUDE`` (in the field's unit;
#: many fields narrow it, e.g. a mass > 0). Beyond it the numerics overflow long before the physics means
#: anything (a 10⁷ m arm, a 10⁷ s⁻² gain).
MAX_MAGNITUDE = 1e6


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _fmt(v) -> str:
    return repr(v)


def _number_or_list(*, length_hint: str, nonneg: bool):
    def check(v):
        if _is_number(v):
            if nonneg and v < 0:
                raise ValueError(f"must be ≥ 0, got {_fmt(v)}")
            return float(v)
        if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
            if nonneg and min(v) < 0:
                raise ValueError(f"every value must be ≥ 0, got {list(v)}")
            return tuple(float(x) for x in v)
        raise ValueError(f"expected a number or a list of numbers ({length_hint}), got {v!r}")

    return check


def _numbers(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(_is_number(x) for x in v)


def _weight(v):
    """A design weight: a number (× I_n), n numbers (the diagonal) or an n × n list."""
    if _is_number(v):
        return float(v)
    if _numbers(v):
        return tuple(float(x) for x in v)
    if isinstance(v, (list, tuple)) and v and all(_numbers(r) and len(r) == len(v) for r in v):
        return tuple(tuple(float(x) for x in r) for r in v)
    raise ValueError(f"expected a number (that number × I), a list of numbers (the diagonal) or a square list of "
                     f"lists, got {v!r}")


def _vec3(v):
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a list of 3 numbers, got {v!r}")


def _pose(v):
    if _numbers(v) and len(v) in (3, 6):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected 3 numbers (plane: x m, y m, φ deg) or 6 (space: x, y, z m, roll, pitch, yaw deg), "
                     f"got {v!r}")


def _inertia(v):
    if _is_number(v):
        return float(v)
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_numbers(r) and len(r) == 3 for r in v):
        return tuple(tuple(float(x) for x in r) for r in v)
    raise ValueError(f"expected a number (kg m²; in space that number × I₃) or a 3×3 list (kg m², about the COM, "
                     f"object axes), got {v!r}")


def _number_or_numbers(v):
    if _is_number(v):
        return float(v)
    if _numbers(v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a number (every axis) or a list of numbers (one per axis), got {v!r}")


def _plain(v):
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def _typed(fn, doc: str):
    return Annotated[Any, PlainValidator(fn), PlainSerializer(_plain), Field(description=doc)]


PerJoint = _typed(_number_or_list(length_hint="one for all joints, or one per joint", nonneg=True), "per joint")
PerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=False), "per comp.")
NonNegPerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=True), "gain")
Weight = _typed(_weight, "scalar × I, diagonal, or n×n")
Vec3 = _typed(_vec3, "3 numbers")
Pose = _typed(_pose, "3 or 6 numbers")
Inertia = _typed(_inertia, "number or 3×3")
Gains = _typed(_number_or_numbers, "number or one per axis")


def _signed(check, *, strict: bool):
    """``check``, then every number > 0 (``strict``) or ≥ 0."""
    def signed(v):
        out = check(v)
        values = out if isinstance(out, tuple) else (out,)
        if any(x <= 0 if strict else x < 0 for x in values):
            raise ValueError(f"{'every value ' if isinstance(out, tuple) else ''}must be {'>' if strict else '≥'} 0, "
                             f"got {_plain(out)!r}")
        return out

    return signed


PositiveGains = _typed(_signed(_number_or_numbers, strict=True), "number > 0 or one per axis")
NonNegGains = _typed(_signed(_number_or_numbers, strict=False), "number ≥ 0 or one per axis")


def _too_big_for_a_float(value) -> int | None:
    """The number of digits (about) of an integer in ``value`` that no float can hold, else ``None``."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**1023:
        return int(value.bit_length() * math.log10(2)) + 1
    if isinstance(value, (list, tuple)):
        return next((d for d in map(_too_big_for_a_float, value) if d is not None), None)
    return None


def _out_of_range(value) -> bool:
    """Whether a validated field value holds a number that is not finite or beyond :data:`MAX_MAGNITUDE`."""
    if isinstance(value, float):
        return not (math.isfinite(value) and abs(value) <= MAX_MAGNITUDE)
    if isinstance(value, (list, tuple)):
        return any(_out_of_range(v) for v in value)
    return False


class _Spec(BaseModel):
    """A scenario table: unknown keys refused, no coercion, and every number finite and within
    ±:data:`MAX_MAGNITUDE` (a field may narrow that range; every field, also one added later, inherits it)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _fits_a_float(cls, data):
        for key, value in data.items() if isinstance(data, dict) else ():
            digits = _too_big_for_a_float(value)
            if digits is not None:  # refused before the field's own check, which would overflow converting it
                raise ValueError(f"{key}: an integer of {digits} digits is beyond the range of every scenario number "
                                 f"(finite and within ±{MAX_MAGNITUDE:g} unless the field says otherwise)")
        return data

    @field_validator("*", mode="after")
    @classmethod
    def _finite(cls, value):
        if _out_of_range(value):
            what = "must be a finite number" if isinstance(value, float) else "every number must be finite"
            raise ValueError(f"{what} within ±{MAX_MAGNITUDE:g} (the range of every scenario number unless its "
                             f"field says otherwise), got {_plain(value)!r}")
        return value


def _set(model: BaseModel, **values) -> None:
    """Fill defaults that depend on other fields into a (frozen) spec, in its validator."""
    for k, v in values.items():
        object.__setattr__(model, k, v)


def _error_poles(v):
    """``[a, b]``: two real numbers > 0 (s⁻¹), the error dynamics (s + a)(s + b) of every coordinate."""
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_number(x) for x in v)):
        raise ValueError(f"expected two numbers [a, b] (s⁻¹), the closed-loop error dynamics (s + a)(s + b) of "
                         f"every object coordinate, got {v!r}")
    a, b = (float(x) for x in v)
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        raise ValueError(f"both poles must be finite and > 0 s⁻¹ (the error decays as e^(-a t), e^(-b t)), "
                         f"got {_plain(list(v))!r}")
    return (a, b)


ErrorPoles = _typed(_error_poles, "two poles > 0 (s⁻¹)")


def _number_list(v):
    if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a list of numbers, one per scheduled coordinate, got {v!r}")


VecN = _typed(_number_list, "one number per scheduled coordinate")
