"""Scenario errors: :class:`ScenarioError` and pydantic's validation errors as one line per field.

Each line is ``dotted.path: what is wrong, got VALUE; what is allowed``; an unknown key
lists the keys allowed in its table, a table's missing keys are one line, and errors of
several entries of one list are one line (:func:`format_validation_error`). The schema is
walked from its root model, given by the caller (:class:`coopmanip.experiments.scenario.Scenario`);
:mod:`coopmanip.experiments.scenario_overrides` shares the walk's helpers.
"""

from __future__ import annotations

import re
import types
import typing
from typing import Annotated, Any, Sequence, Union

from pydantic import BaseModel, ValidationError

from coopmanip.experiments.scenario_values import _fmt


class ScenarioError(ValueError):
    """A scenario that cannot be read or is invalid; one line per problem in ``lines``."""

    def __init__(self, lines: str | Sequence[str]):
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


def _unwrap(tp):
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return _unwrap(args[0])
    return tp


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_models(tp) -> dict[str, type[BaseModel]] | None:
    """For a tagged union of specs, ``{kind: model}``."""
    if typing.get_origin(tp) not in (Union, types.UnionType):
        return None
    out = {}
    for a in typing.get_args(tp):
        a = _unwrap(a)
        if not (_is_model(a) and "kind" in a.model_fields):
            return None
        out[typing.get_args(a.model_fields["kind"].annotation)[0]] = a
    return out


def _walk(loc, root: type[BaseModel]) -> tuple[str, Any]:
    """Dotted display path of a pydantic ``loc`` under the model ``root`` and the type found there (tags
    dropped)."""
    tp: Any = root
    path = ""
    for el in loc:
        tp = _unwrap(tp)
        tags = _union_models(tp)
        if tags is not None and el in tags:
            tp = tags[el]
            continue
        if isinstance(el, int):
            path += f"[{el}]"
            args = typing.get_args(tp)
            tp = args[0] if args else None
            continue
        path += ("." if path else "") + str(el)
        tp = tp.model_fields[el].annotation if _is_model(tp) and el in tp.model_fields else None
    return path, _unwrap(tp) if tp is not None else None


def _allowed_keys(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


def _table_name(path: str, model) -> str:
    """How a message names the table at ``path`` (``""``: the root, the top level of the file)."""
    if not path:
        return "the top level"
    kind = ""
    if _is_model(model) and "kind" in model.model_fields:
        kind = f" (kind = {typing.get_args(model.model_fields['kind'].annotation)[0]!r})"
    return f"[{path}]{kind}"


def _one_line_per_field(errors: list[tuple[str, str]]) -> list[str]:
    """Errors of several entries of one list (``arms[0].x``, ``arms[1].x`` …) as one line: the first, and how
    many more (one bad value is one line)."""
    first: dict[str, int] = {}
    more: dict[str, int] = {}
    out: list[str] = []
    for path, line in errors:
        base = re.sub(r"\[\d+\]", "[]", path)
        if base in first and base != path:
            more[base] = more.get(base, 0) + 1
            continue
        first.setdefault(base, len(out))
        out.append(line)
    for base, k in more.items():
        out[first[base]] += f" (and {k} more {'entry' if k == 1 else 'entries'} of {base.split('[]')[0]})"
    return out


def format_validation_error(err: ValidationError, root: type[BaseModel]) -> list[str]:
    """One line per error of validating the model ``root``: ``dotted.path: what is wrong, got VALUE; what is
    allowed``; errors of several entries of one list are one line (:func:`_one_line_per_field`)."""
    return _one_line_per_field(_validation_lines(err, root))


def _validation_lines(err: ValidationError, root: type[BaseModel]) -> list[tuple[str, str]]:
    lines: list[tuple[str, str]] = []
    missing: dict[str, tuple[int, list[str]]] = {}
    for e in err.errors(include_url=False):
        loc, kind, value = e["loc"], e["type"], e.get("input")
        msg = e["msg"]
        if kind == "extra_forbidden":
            parent_path, parent = _walk(loc[:-1], root)
            path, _ = _walk(loc, root)
            allowed = _allowed_keys(parent) if _is_model(parent) else "?"
            table = _table_name(parent_path, parent)
            lines.append((path, f"{path}: unknown key in {table}; allowed keys: {allowed}"))
            continue
        path, tp = _walk(loc, root)
        if kind == "missing":  # the required keys a table lacks: one line for the table
            parent, _, key = path.rpartition(".")
            at = missing.setdefault(parent, (len(lines), []))
            if not at[1]:
                lines.append((path, ""))
            at[1].append(key)
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            ctx = e.get("ctx", {})
            expected = ctx.get("expected_tags", ", ".join(repr(k) for k in _union_models(tp) or ()))
            got = f"got {ctx['tag']!r}" if "tag" in ctx else "missing"
            tag = ctx.get("discriminator", "kind").strip(chr(39))
            lines.append((path, f"{path}.{tag}: {got}; allowed: {expected}"))
        elif kind == "value_error" and (tp is None or _is_model(tp)):
            text = msg.removeprefix("Value error, ")
            lines.append((path, f"{path}.{text}" if path and not text.startswith(path) else text))
        else:
            text = msg.removeprefix("Value error, ").replace("Input should be", "must be")
            if kind in ("model_type", "model_attributes_type", "dict_type"):
                text = "must be a table"
            shown = _fmt(value) if not isinstance(value, dict) else "a table"
            if "got" not in text:
                text = f"{text}, got {shown}"
            lines.append((path, f"{path}: {text}"))
    for parent, (at, keys) in missing.items():
        path = f"{parent}.{keys[0]}" if parent else keys[0]
        more = f" (and {', '.join(keys[1:])}" + (f" of [{parent}])" if parent else ")") if keys[1:] else ""
        lines[at] = (path, f"{path}: required, missing{more}")
    return lines

