"""Errors raised by the controller syntheses."""

from __future__ import annotations

__all__ = ["SynthesisError"]


class SynthesisError(ValueError):
    """A controller synthesis failed or was asked something it cannot do.

    The message says which condition failed, with the numbers involved, and
    what to change (a weight, the attenuation level, the parameter box, a
    solver option) to make the synthesis succeed.
    """
