"""``--set`` overrides of a scenario: dotted ``key=value`` strings applied to its raw data.

The value is a TOML literal, a bare word a string; keys are checked against the schema
as they are applied, and a list field takes 0-based indexes (:func:`apply_overrides`).
"""

from __future__ import annotations

import copy
import re
import tomllib
import typing
from typing import Any, Sequence

from pydantic import BaseModel

from coopmanip.experiments.scenario_errors import (
    ScenarioError,
    _allowed_keys,
    _is_model,
    _table_name,
    _union_models,
    _unwrap,
)
from coopmanip.experiments.scenario_schema import Scenario
from coopmanip.experiments.scenario_values import MAX_MAGNITUDE


def _field_type(model: type[BaseModel], key: str):
    return _unwrap(model.model_fields[key].annotation)


def toml_value(text: str):
    """The value of ``text`` read as a TOML literal (a ``--set`` value), or the stripped text itself where it is
    not one (a bare word: a string); ``ValueError`` for an integer literal beyond Python's conversion limit
    (4300 digits). The one reading of ``--set`` values, for scenarios and uncertainty tables alike."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def _parse_value(key: str, text: str):
    try:
        return toml_value(text)
    except ValueError:  # an integer literal beyond Python's conversion limit (4300 digits)
        raise ScenarioError(f"--set {key}: {text.strip()[:12]}… has more digits than any scenario number (finite "
                            f"and within ±{MAX_MAGNITUDE:g} unless the field says otherwise)") from None


#: One part of an override key: a field name and any 0-based list indexes, ``arms``, ``arms[1]``,
#: ``waypoints[2][0]``.
_KEY_PART = re.compile(r"(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<indexes>(?:\[[0-9]+\])*)")


def _split_key(item: str, key: str) -> list[tuple[str, list[int]]]:
    """``system.arms[1].base`` as ``[("system", []), ("arms", [1]), ("base", [])]``; a malformed key refused."""
    parts = []
    for text in key.split("."):
        match = _KEY_PART.fullmatch(text.strip())
        if match is None:
            raise ScenarioError(f"--set {item!r}: expected dotted.key=value with 0-based list indexes where a field "
                                f"is a list, e.g. controller.gamma=3 or system.arms[1].base=[1.1, 0, 0, 0, 0, 180]")
        parts.append((match["name"], [int(i) for i in re.findall(r"[0-9]+", match["indexes"])]))
    return parts


def _list_element_type(tp):
    """The entry type of a list field's type (``None``: not a list)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) is list:
        args = typing.get_args(tp)
        return _unwrap(args[0]) if args else Any
    return None


def _index_into(key: str, shown: str, node: Any, tp, index: int) -> tuple[Any, Any]:
    """Entry ``index`` of the list ``node`` (a field of type ``tp``, named ``shown``): the entry and its type.
    An index on a field that is not a list, or past the list's end, is refused naming the key."""
    entry_type = _list_element_type(tp)
    if entry_type is None and not (tp is Any and isinstance(node, list)):
        raise ScenarioError(f"--set {key}: {shown} is not a list, so [{index}] indexes nothing; drop the index")
    if not isinstance(node, list) or index >= len(node):
        size = len(node) if isinstance(node, list) else 0
        allowed = f"indexes are 0-based, 0..{size - 1}" if size else "there is no entry to index"
        raise ScenarioError(f"--set {key}: index {index} is out of range: {shown} has {size} "
                            f"{'entry' if size == 1 else 'entries'} in this scenario ({allowed}); give an index "
                            f"in range, or set the whole list")
    return node[index], (Any if entry_type is None else entry_type)


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply dotted ``key=value`` overrides to raw scenario data (a copy is returned).

    Keys are checked against the schema as they are applied; an unknown key raises
    :class:`ScenarioError` listing the keys allowed at that level. A list field takes 0-based
    indexes into the scenario's list: ``system.arms[1].base=[1.2, 0, 0, 0, 0, 180]``,
    ``faults[0].time=1.0``, ``system.object.grasps[0]=[...]``; an index past the list's end, or on
    a field that is not a list, is refused naming the key.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected dotted.key=value, e.g. controller.gamma=3")
        parts = _split_key(item, key)
        value = _parse_value(key, text)
        model: Any = Scenario
        node: Any = data
        shown = ""
        for depth, (part, indexes) in enumerate(parts):
            here = shown
            tags = _union_models(model)
            if tags is not None:  # the controller table: its keys depend on its kind
                kind = node.get("kind")
                if kind not in tags:
                    raise ScenarioError(
                        f"--set {key}: set {here}.kind first (one of {', '.join(map(repr, tags))}), "
                        f"got {kind!r}"
                    )
                model = tags[kind]
            if not _is_model(model):
                raise ScenarioError(f"--set {key}: {here} is a value, not a table")
            if part not in model.model_fields:
                raise ScenarioError(
                    f"--set {key}: unknown key {part!r} in {_table_name(here, model)}; "
                    f"allowed keys: {_allowed_keys(model)}"
                )
            shown = f"{here}.{part}" if here else part
            last = depth == len(parts) - 1
            if not indexes:
                if last:
                    if tags is not None and part == "kind" and node.get("kind") != value:
                        node.clear()  # another controller kind: start from its defaults
                    node[part] = value
                    break
                child = node.get(part)
                if not isinstance(child, dict):
                    child = {}
                    node[part] = child
                node, model = child, _field_type(model, part)
                continue
            container, tp = node.get(part), _field_type(model, part)
            holder, slot = node, part
            for index in indexes:
                entry, tp = _index_into(key, shown, container, tp, index)
                shown += f"[{index}]"
                holder, slot, container = container, index, entry
            if last:
                holder[slot] = value
                break
            if not _is_model(tp):
                raise ScenarioError(f"--set {key}: {shown} is a value, not a table")
            if not isinstance(container, dict):
                container = {}
                holder[slot] = container
            node, model = container, tp
    return data
