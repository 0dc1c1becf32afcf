"""The bundled scenarios: names and one-line descriptions."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from coopmanip.experiments.scenario import bundled_dir, bundled_names

__all__ = ["ScenarioInfo", "list_scenarios"]


@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    description: str
    path: Path


def list_scenarios() -> list[ScenarioInfo]:
    """Every bundled scenario, sorted by name, with its ``description``."""
    out = []
    for name in bundled_names():
        path = bundled_dir() / f"{name}.toml"
        try:
            description = str(tomllib.loads(path.read_text(encoding="utf-8")).get("description", ""))
        except (OSError, tomllib.TOMLDecodeError) as err:
            description = f"(unreadable: {err})"
        out.append(ScenarioInfo(name, description, path))
    return out
