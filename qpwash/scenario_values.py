"""Scenario values both formats read the same way: numbers, weights, the 2-DOF ride, the baselines' tables.

The 2-DOF reader (:mod:`qpwash.scenario`) and the six-DOF one
(:mod:`qpwash.scenario6`) both use these, so they live below both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError, ScenarioError
from .ride import Ride, builtin_ride, random_attitude_ride, random_ride, ride_from_csv

__all__ = [
    "BASELINE_SECTIONS",
    "RIDE_KEYS",
    "baseline_tables",
    "freeze_weights",
    "number",
    "read_ride",
]

_RANDOM_KEYS = ("seed", "theta_dot_rms", "a_x_rms", "bandwidth_hz")
_ATTITUDE_KEYS = ("seed", "theta_rms", "a_x_rms", "bandwidth_hz")
_OPTION_KEYS = tuple(dict.fromkeys((*_RANDOM_KEYS, *_ATTITUDE_KEYS)))
_RANDOM_RIDES: dict[str, tuple[tuple[str, ...], Any]] = {
    "random": (_RANDOM_KEYS, random_ride),
    "random-attitude": (_ATTITUDE_KEYS, random_attitude_ride),
}
RIDE_KEYS = ("builtin", "csv", "duration", *_OPTION_KEYS)
"""The keys of a 2-DOF ``[trajectory]`` table."""

BASELINE_SECTIONS = ("lqr", "classical")
"""The baselines' own tables: handed to them unvalidated (:mod:`qpwash.baselines` reads them)."""


def freeze_weights(owner: object, label: str, w: NDArray[np.float64], size: int) -> None:
    """Check a diagonal weight (``size`` finite entries >= 0) and set it read-only on a frozen ``owner``."""
    if w.shape != (size,):
        raise ScenarioError(f"weights {label} must have {size} entries, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ScenarioError(f"weights {label} must be finite and >= 0, got {w.tolist()}")
    w.setflags(write=False)
    object.__setattr__(owner, label, w)


def number(value: Any, where: str, *, allow_inf: bool = False) -> float:
    """``value`` as a float: a finite number (``allow_inf``: also ``"inf"`` or an infinite one)."""
    if isinstance(value, str) and allow_inf and value.strip().lower() in ("inf", "+inf", "infinity"):
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ScenarioError(f"{where}: expected a finite number, got {value}")
    return value


def read_ride(table: Mapping[str, Any], dt: float, base_dir: Path, where: str) -> Ride:
    """The 2-DOF ride of a ``[trajectory]`` table: a builtin or a CSV file (relative to ``base_dir``)."""
    has_csv, has_builtin = "csv" in table, "builtin" in table
    if has_csv == has_builtin:
        raise ScenarioError(f"{where}: [trajectory] needs exactly one of 'builtin' or 'csv'")
    try:
        if has_csv:
            for key in ("duration", *_OPTION_KEYS):
                if key in table:
                    raise ScenarioError(
                        f"{where}: [trajectory] {key!r} is not allowed with 'csv' "
                        "(the file gives the samples)"
                    )
            csv = table["csv"]
            if not isinstance(csv, str):
                raise ScenarioError(f"{where}: [trajectory] csv: expected a path string, got {csv!r}")
            csv_path = Path(csv)
            return ride_from_csv(csv_path if csv_path.is_absolute() else base_dir / csv_path, dt)
        builtin = table["builtin"]
        if not isinstance(builtin, str):
            raise ScenarioError(f"{where}: [trajectory] builtin: expected a string, got {builtin!r}")
        if "duration" not in table:
            raise ScenarioError(f"{where}: [trajectory] missing key 'duration' (s)")
        duration = number(table["duration"], f"{where}: [trajectory] duration")
        if builtin in _RANDOM_RIDES:
            allowed, make = _RANDOM_RIDES[builtin]
            options: dict[str, Any] = {}
            for key in _OPTION_KEYS:
                if key not in table:
                    continue
                if key not in allowed:
                    raise ScenarioError(
                        f"{where}: [trajectory] {key!r} does not apply to builtin {builtin!r} "
                        f"(its options: {', '.join(allowed)})"
                    )
                if key == "seed":
                    seed = table[key]
                    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                        raise ScenarioError(
                            f"{where}: [trajectory] seed: expected an integer >= 0, got {seed!r}"
                        )
                    options[key] = seed
                else:
                    options[key] = number(table[key], f"{where}: [trajectory] {key}")
            ride: Ride = make(duration, dt, **options)
            return ride
        for key in _OPTION_KEYS:
            if key in table:
                raise ScenarioError(
                    f"{where}: [trajectory] {key!r} applies only to builtins 'random' and 'random-attitude'"
                )
        return builtin_ride(builtin, duration, dt)
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError(f"{where}: [trajectory] {exc}") from None


def baseline_tables(data: Mapping[str, Any], where: str) -> dict[str, Mapping[str, Any]]:
    """The raw ``[lqr]`` and ``[classical]`` tables of a scenario mapping (each must be a table).

    Their keys and values are the baselines' business: :mod:`qpwash.baselines`
    validates them where it uses them (``qpwash compare`` does before any work).
    """
    out: dict[str, Mapping[str, Any]] = {}
    for section in BASELINE_SECTIONS:
        if section in data:
            if not isinstance(data[section], Mapping):
                raise ScenarioError(f"{where}: [{section}] must be a table")
            out[section] = dict(data[section])
    return out
