"""Input validation shared by the public math (clear ValueErrors, never NaNs)."""

from __future__ import annotations

import math

import numpy as np


def finite_array(value, name: str, shape_hint: str | None = None) -> np.ndarray:
    """Returns ``value`` as a float array, raising ValueError if any entry is not finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric, got {value!r}") from err
    if not np.all(np.isfinite(arr)):
        hint = f" ({shape_hint})" if shape_hint else ""
        raise ValueError(f"{name} must contain only finite numbers{hint}; got {arr!r}")
    return arr


def finite_floats(values: list, name: str) -> list:
    """:func:`finite_array` for a list of plain floats on a 1 kHz path: the same check and message
    without NumPy's per-call cost. Returns ``values``."""
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{name} must contain only finite numbers; got {np.asarray(values)!r}")
    return values


def batch_of(value, name: str, row_shape: tuple[int, ...]) -> tuple[np.ndarray, bool]:
    """Reads ``value`` as one item of ``row_shape`` or a batch ``(N, *row_shape)``.

    Returns:
      (batch array of shape (N, *row_shape), True when the input was a single item).
    """
    arr = finite_array(value, name)
    k = len(row_shape)
    if arr.shape == row_shape:
        return arr[np.newaxis], True
    if arr.ndim == k + 1 and arr.shape[1:] == row_shape and arr.shape[0] > 0:
        return arr, False
    want = "x".join(str(n) for n in row_shape)
    raise ValueError(
        f"{name} must have shape ({want}) or (N, {want.replace('x', ', ')}) "
        f"with N >= 1; got shape {arr.shape}"
    )


def positive(value, name: str) -> float:
    """A finite, strictly positive scalar."""
    x = float(finite_array(value, name))
    if not x > 0.0:
        raise ValueError(f"{name} must be > 0; got {x}")
    return x


# --- config validation: a real number in a documented range ----------------------------

def is_number(value) -> bool:
    """A real number (Python or NumPy int or float), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _interval(low: float, high: float, low_open: bool, high_open: bool, unit: str) -> str:
    text = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    return f"{text} {unit}" if unit else text


def number_in(value, name: str, low: float, high: float, unit: str = "", low_open: bool = False,
              high_open: bool = False) -> float:
    """``value`` as a float when it is a number in ``[low, high]`` (ends open as asked).

    Raises:
      ValueError: ``"<name> must be a number in [low, high] <unit>; got <value>"`` for a
        non-number (None, a string, a bool, a list), NaN, ±inf or a value out of range.
    """
    where = _interval(low, high, low_open, high_open, unit)
    if not is_number(value):
        raise ValueError(f"{name} must be a number in {where}; got {_show(value)}")
    x = float(value)
    above = x > low if low_open else x >= low
    below = x < high if high_open else x <= high
    if not (above and below):  # NaN fails both
        raise ValueError(f"{name} must lie in {where}; got {x:g}")
    return x


def integer_in(value, name: str, low: int, high: int | None = None) -> int:
    """``value`` when it is an integer (not a bool) in ``[low, high]`` (``high`` None: no upper bound)."""
    where = f">= {low}" if high is None else f"in [{low}, {high}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer {where}; got {_show(value)}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name} must be an integer {where}; got {value!r}")
    return int(value)


def numbers(value, name: str, size: int | None = None) -> np.ndarray:
    """``value`` as a 1-D float array when it is a list (tuple, 1-D array) of ``size`` numbers."""
    count = "" if size is None else f"{size} "
    if not isinstance(value, (list, tuple, np.ndarray)) or (isinstance(value, np.ndarray) and value.ndim != 1):
        raise ValueError(f"{name} must be a list of {count}numbers; got {_show(value)}")
    if size is not None and len(value) != size:
        raise ValueError(f"{name} must be a list of {count}numbers; got {len(value)} entries: {_show(value)}")
    for k, v in enumerate(value):
        if not is_number(v):
            raise ValueError(f"{name}[{k}] must be a number; got {_show(v)}")
    return np.asarray(value, dtype=float).reshape(-1)


def numbers_in(value, name: str, size: int, low, high, unit="", low_open: bool = False,
               labels: tuple[str, ...] | None = None) -> np.ndarray:
    """A list of ``size`` numbers, entry ``k`` in ``[low[k], high[k]]`` (scalars: the same for all).

    ``unit`` and ``labels`` (what each entry is, e.g. ``"translational"``) may be per entry too.
    """
    arr = numbers(value, name, size)
    per = lambda x: x if isinstance(x, (list, tuple)) else [x] * size  # noqa: E731
    lows, highs, units = per(low), per(high), per(unit)
    for k, x in enumerate(arr):
        label = f" ({labels[k]})" if labels else ""
        number_in(float(x), f"{name}[{k}]{label}", lows[k], highs[k], units[k], low_open=low_open)
    return arr


def magnitude(vector) -> float:
    """Euclidean norm of a finite vector without overflow (``|(1e300, 0, 0)|`` is 1e300, not inf)."""
    v = np.asarray(vector, dtype=float)
    m = float(np.max(np.abs(v))) if v.size else 0.0
    return 0.0 if m == 0.0 or not np.isfinite(m) else m * float(np.linalg.norm(v / m))


def _show(value) -> str:
    """A value for a message: its repr (cut at 60 characters) and, for non-numbers, its type."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    if value is None or is_number(value):
        return text
    return f"{text} ({type(value).__name__})"
