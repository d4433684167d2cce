"""Input validation shared by the public math (clear ValueErrors, never NaNs)."""

from __future__ import annotations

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
