"""The checks a LeafSystem's constructor makes of its own arguments (a plant, a period, an
optional config object): one line naming the argument, before anything is declared."""

from __future__ import annotations

import math


def positive_period(value, name: str = "period", unit: str = "s") -> float:
    """A finite, strictly positive period [s] (or another positive quantity, in ``unit``)."""
    try:
        period = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0 {unit}; got {value!r}") from None
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"{name} must be > 0 {unit}; got {period:g}")
    return period


def optional_instance(value, cls: type, name: str):
    """``value`` when it is None or a ``cls``; ValueError naming ``name`` otherwise."""
    if value is not None and not isinstance(value, cls):
        raise ValueError(f"{name} must be a {cls.__name__} or None; got {type(value).__name__}")
    return value


def require_finalized(plant, system: str) -> None:
    """ValueError unless the MultibodyPlant ``plant`` is finalized (``system``: what is being built on it)."""
    if not plant.is_finalized():
        raise ValueError(f"plant must be finalized before building the {system}")


__all__ = ["positive_period", "optional_instance", "require_finalized"]
