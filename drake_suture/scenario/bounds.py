"""Each field of a scenario declares its unit, what it is, and its range, once, in its
dataclass field's metadata (:func:`entry`). The ``validate()`` methods check every declared
range through :func:`check_bounds`; the fields table and the bounds table of the docs are
generated from the same metadata (``python -m drake_suture.scenario fields``, ``... bounds``).

A bound a single range cannot say (a period that must be a multiple of the plant step, the
CLIK gain's ``2 / teleop_period``, the entries of a shove) carries its range as text for the
tables (``text=``) and is checked by its class's ``validate()``.
"""

import dataclasses
import typing

import numpy as np

from drake_suture._checks import integer_in, number_in, numbers_in


@dataclasses.dataclass(frozen=True)
class Bound:
    """A field's range: ``[low, high]`` (ends open as asked), per entry for a list of ``size``
    numbers (``low``, ``high``, ``unit`` may then be per entry, ``labels`` says what each is),
    or an integer in ``[low, high]`` (``high`` None: no upper bound). ``why``: the reason for
    the range, for the docs; ``text``: the range as the docs show it when code checks it."""

    low: typing.Any = None
    high: typing.Any = None
    unit: typing.Any = ""
    low_open: bool = False
    high_open: bool = False
    size: typing.Optional[int] = None
    labels: typing.Optional[tuple] = None
    integer: bool = False
    text: str = ""
    why: str = ""

    @property
    def checked(self) -> bool:
        """Whether :func:`check_bounds` checks it (else its class's ``validate()`` does)."""
        return self.low is not None

    def describe(self) -> str:
        """The range as the bounds table shows it, e.g. ``(0, 20] N``."""
        if self.text or not self.checked:
            return self.text
        if self.integer:
            return f"integer ≥ {self.low:g}" if self.high is None else f"integer in [{self.low:g}, {self.high:g}]"
        lows = self.low if isinstance(self.low, (list, tuple)) else [self.low] * (self.size or 1)
        highs = self.high if isinstance(self.high, (list, tuple)) else [self.high] * (self.size or 1)
        units = self.unit if isinstance(self.unit, (list, tuple)) else [self.unit] * (self.size or 1)
        parts = []
        for k, (lo, hi, unit) in enumerate(zip(lows, highs, units)):
            text = (f"{'(' if self.low_open else '['}{lo:g}, {hi:g}{')' if self.high_open else ']'}"
                    + (f" {unit}" if unit else "")).replace("*", "·")
            if self.labels is not None and len(set(map(str, zip(lows, highs, units)))) > 1:
                text = f"{self.labels[k]} {text}"
            parts.append(text)
        unique = list(dict.fromkeys(parts))
        prefix = "each in " if self.size and len(unique) == 1 and self.size > 1 else ""
        return prefix + ", ".join(unique)


def entry(default=dataclasses.MISSING, *, default_factory=dataclasses.MISSING, what: str, unit: str = "",
          bound: typing.Optional[Bound] = None):
    """A dataclass field with its docs (``unit`` as the fields table shows it, ``what`` it is)
    and its range (:class:`Bound`)."""
    metadata = {"what": what, "unit": unit, "bound": bound}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_bounds(obj, prefix: str = "") -> None:
    """Checks every field of ``obj`` whose metadata declares a checked :class:`Bound`, in
    declaration order. Raises ValueError naming the first bad one (``prefix`` + its name) and
    its range."""
    for f in dataclasses.fields(obj):
        bound = f.metadata.get("bound")
        if bound is None or not bound.checked:
            continue
        name, value = prefix + f.name, getattr(obj, f.name)
        if bound.integer:
            integer_in(value, name, bound.low, bound.high)
        elif bound.size is not None:
            numbers_in(value, name, bound.size, bound.low, bound.high, bound.unit, low_open=bound.low_open,
                       labels=bound.labels)
        else:
            number_in(value, name, bound.low, bound.high, bound.unit, low_open=bound.low_open,
                      high_open=bound.high_open)


def contents(value):
    """A hashable, exact image of a config's contents, for "has it changed since it was
    validated?": dataclasses field by field, lists and arrays entry by entry as Python numbers
    (exact, whatever NumPy's print options), Drake structs (``schema.Transform``) as their YAML."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__name__,) + tuple((f.name, contents(getattr(value, f.name)))
                                               for f in dataclasses.fields(value))
    if isinstance(value, np.ndarray):
        return ("ndarray", value.dtype.str, value.shape, tuple(np.ravel(value).tolist()))
    if isinstance(value, (list, tuple)):
        return (type(value).__name__,) + tuple(contents(v) for v in value)
    if isinstance(value, dict):
        return ("dict",) + tuple((repr(k), contents(v)) for k, v in value.items())
    if getattr(type(value), "__fields__", None) is not None:  # a Drake serializable struct
        from pydrake.common.yaml import yaml_dump_typed

        return (type(value).__name__, yaml_dump_typed(value))
    return (type(value).__name__, value)


def leaf_fields(cls, prefix: str = "") -> list:
    """``(dotted name, dataclasses.Field, type hint)`` of every leaf field of ``cls`` (nested
    config dataclasses walked), in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            out += leaf_fields(hint, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, f, hint))
    return out


__all__ = ["Bound", "entry", "check_bounds", "contents", "leaf_fields"]
