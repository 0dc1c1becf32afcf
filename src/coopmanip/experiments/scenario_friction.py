"""Friction defaults of scenarios: the bundled rig's calibration (SPEC §6) and the assumption for
arms from URDF.

The planar defaults are read once from the bundled ``calibration.toml`` (written by
``coopmanip calibrate --write``, :mod:`coopmanip.experiments.calibration`): the plant's
friction (:data:`DEFAULT_COULOMB`, :data:`DEFAULT_VISCOUS`) and the controller's estimate
(:data:`DEFAULT_COMPENSATION_COULOMB`, :data:`DEFAULT_COMPENSATION_VISCOUS`).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from coopmanip.experiments.scenario_errors import ScenarioError
from coopmanip.experiments.scenario_values import _is_number

#: The calibration of the bundled rig (SPEC §6), plain data written by ``coopmanip calibrate --write``.
CALIBRATION_FILE = Path(str(resources.files("coopmanip") / "calibration.toml"))


def read_calibration(path: Path = CALIBRATION_FILE) -> dict[str, Any]:
    """The friction calibration (:mod:`coopmanip.experiments.calibration`) as plain data."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ScenarioError(f"{path}: cannot read the friction calibration: {err}") from None
    for key in ("compensated_coulomb", "residual_coulomb", "viscous_per_coulomb"):
        if not (_is_number(data.get(key)) and data[key] >= 0):
            raise ScenarioError(f"{path}: {key}: expected a number ≥ 0, got {data.get(key)!r}")
    return data


#: Joint friction of arms from URDF (every joint) when ``[plant]`` gives none: viscous
#: 0.5 N m s/rad and Coulomb 0.3 N m. An assumption of the order of a UR5-class joint's (strain-wave
#: gears; no identified UR5e set is bundled), a few per cent of the gravity torques it acts against
#: (≈ 10–20 N m at the shoulders); the controllers do not model it.
SPATIAL_VISCOUS = 0.5
SPATIAL_COULOMB = 0.3


#: The calibration behind the friction defaults (the fitted numbers, where and when; its file
#: header names the fit). Every other number a reproduction reports is a prediction.
FRICTION_CALIBRATION: dict[str, Any] = read_calibration()
#: Fixed ratio of viscous (N m s/rad) to Coulomb (N m) friction, an assumption of the fit, for the
#: plant and the estimate alike.
VISCOUS_PER_COULOMB = float(FRICTION_CALIBRATION["viscous_per_coulomb"])
#: The controller's friction estimate on every active joint (N m; N m s/rad): the compensated level.
DEFAULT_COMPENSATION_COULOMB = float(FRICTION_CALIBRATION["compensated_coulomb"])
DEFAULT_COMPENSATION_VISCOUS = VISCOUS_PER_COULOMB * DEFAULT_COMPENSATION_COULOMB
#: The plant's friction on every joint: the compensated level plus the residual (true − estimate).
DEFAULT_COULOMB = DEFAULT_COMPENSATION_COULOMB + float(FRICTION_CALIBRATION["residual_coulomb"])
DEFAULT_VISCOUS = VISCOUS_PER_COULOMB * DEFAULT_COULOMB
