"""Statistics the reports share: shifted geometric means, log-log slopes, Markdown tables."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError

__all__ = [
    "SHIFT",
    "Slope",
    "fit_slope",
    "format_number",
    "markdown_table",
    "reference_slope",
    "shgeom",
]

SHIFT = 10.0
"""Shift of the shifted geometric mean, as in qpbenchmark."""


def shgeom(values: ArrayLike, shift: float = SHIFT) -> float:
    """Shifted geometric mean ``exp(mean(log(v + shift))) - shift`` (qpbenchmark, Mittelmann).

    Evaluated as ``shift * expm1(mean(log1p(v / shift)))``, the same number
    without the cancellation that makes values far below the shift (residuals
    of 1e-12 against a shift of 10) vanish into rounding.

    Raises
    ------
    InputError
        For a negative value, a shift below 1 or no values.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        raise InputError("shifted geometric mean of no values")
    if np.any(v < 0) or np.any(np.isnan(v)):
        raise InputError(f"shifted geometric mean needs values >= 0, got {v[(v < 0) | np.isnan(v)][:3]}")
    if shift < 1.0:
        raise InputError(f"shift must be >= 1, got {shift}")
    return float(shift * np.expm1(np.mean(np.log1p(v / shift))))


@dataclass(frozen=True)
class Slope:
    """Least-squares fit ``log10 y = slope log10 N + intercept``.

    Attributes
    ----------
    slope, stderr
        The exponent and its standard error (NaN with two points).
    intercept
        ``log10`` of the fitted value at N = 1.
    n_points, N_min, N_max
        The points used.
    """

    slope: float
    stderr: float
    intercept: float
    n_points: int
    N_min: float
    N_max: float

    def text(self) -> str:
        """``"2.03 ± 0.05"``, or ``"n/a"`` without a fit."""
        if not math.isfinite(self.slope):
            return "n/a"
        if not math.isfinite(self.stderr):
            return f"{self.slope:.2f}"
        return f"{self.slope:.2f} ± {self.stderr:.2f}"

    def predict(self, N: float) -> float:
        """Fitted value at ``N``."""
        return float(10 ** (self.intercept + self.slope * math.log10(N)))


_NO_FIT = Slope(math.nan, math.nan, math.nan, 0, math.nan, math.nan)


def fit_slope(N: ArrayLike, y: ArrayLike, *, last: int | None = None, min_points: int = 2) -> Slope:
    """Fit the log-log slope of ``y`` against ``N`` over positive, finite points.

    Parameters
    ----------
    N, y
        Sizes and values (e.g. medians over repeats).
    last
        Use only the ``last`` largest sizes.
    min_points
        Fewer usable points give a slope of NaN.
    """
    n_arr = np.asarray(N, dtype=float)
    y_arr = np.asarray(y, dtype=float)
    keep = np.isfinite(n_arr) & np.isfinite(y_arr) & (n_arr > 0) & (y_arr > 0)
    n_arr, y_arr = n_arr[keep], y_arr[keep]
    order = np.argsort(n_arr)
    n_arr, y_arr = n_arr[order], y_arr[order]
    if last is not None:
        n_arr, y_arr = n_arr[-last:], y_arr[-last:]
    if n_arr.size < max(min_points, 2) or np.unique(n_arr).size < 2:
        return _NO_FIT
    x, z = np.log10(n_arr), np.log10(y_arr)
    A = np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    stderr = math.nan
    if x.size > 2:
        resid = z - A @ coef
        s2 = float(resid @ resid) / (x.size - 2)
        stderr = math.sqrt(s2 / float(np.sum((x - x.mean()) ** 2)))
    return Slope(float(coef[0]), stderr, float(coef[1]), int(x.size), float(n_arr[0]), float(n_arr[-1]))


_REFERENCE: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "O(N^3)": lambda n: n**3,
    "O(N^2)": lambda n: n**2,
    "O(N log N)": lambda n: n * np.log2(n),
    "O(N)": lambda n: n,
}


def reference_slope(complexity: str, N: ArrayLike) -> float:
    """Log-log slope of a complexity class (``"O(N log N)"`` ...) over the sizes ``N``; NaN if unknown."""
    function = _REFERENCE.get(complexity)
    n_arr = np.asarray(sorted(set(np.asarray(N, dtype=float).tolist())), dtype=float)
    if function is None or n_arr.size < 2:
        return math.nan
    return fit_slope(n_arr, function(n_arr)).slope


def format_number(value: Any, digits: int = 3) -> str:
    """Compact text for a table cell: ``3.14``, ``1.2e-07``, ``-`` for NaN/None."""
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(number):
        return "-"
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    if number == 0:
        return "0"
    if 1e-3 <= abs(number) < 1e5:
        return f"{number:.{digits}g}"
    return f"{number:.{max(digits - 1, 1)}e}"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]], align: str = "") -> str:
    """A GitHub Markdown table; cells are formatted by :func:`format_number` unless strings.

    ``align`` is one letter per column (``l`` or ``r``); default: first column left, others right.
    """
    align = align or "l" + "r" * (len(headers) - 1)
    marks = {"l": ":---", "r": "---:"}
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(marks[a] for a in align) + "|"]
    for row in rows:
        cells = [c if isinstance(c, str) else format_number(c) for c in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
