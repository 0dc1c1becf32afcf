"""Bundled robot descriptions (URDF text), read from the installed package."""

from __future__ import annotations

from importlib.resources import files

__all__ = ["bundled_urdf", "BUNDLED"]

#: Bundled URDF files by name; each file's header names the source of its numbers.
BUNDLED = ("ur5e", "panda")


def bundled_urdf(name: str) -> str:
    """The text of a bundled URDF (``"ur5e"``, ``"panda"``)."""
    if name not in BUNDLED:
        raise ValueError(f"robot: {name!r} is not bundled; bundled robots are {list(BUNDLED)}")
    return files(__package__).joinpath(f"{name}.urdf").read_text()
