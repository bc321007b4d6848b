"""Reading the scenario's ``[lqr]`` and ``[classical]`` tables: keys, types, ranges.

.. code-block:: toml

    [lqr]                        # every key optional
    Q = [1.0, 1.0]               # sensation error weight (default: [weights] Q)
    R = [0.25, 1.04]             # u_s weight (default: 1/limit^2 of theta_dot, a_x)
    R_d = [25.0, 723.0, 0.0]     # x_d = [v, d, theta] weight (default: 1/limit^2, 0 if inf)
    omega_r = 2.0                # rotational break frequency [rad/s]
    omega_t = 0.5                # translational break frequency [rad/s]
    tolerance = 1e-9             # accepted relative limit violation
    scale_rtol = 1e-3            # bisection stop
    max_trials = 60

    [classical]                  # every key optional; see ClassicalParameters
    omega_x = 2.5
    zeta_x = 1.0
    omega_b = 0.5
    omega_lp = 5.0
    zeta_lp = 1.0
    tilt_rate_max = 0.05236      # [rad/s]
    omega_theta = 0.5
    zeta_theta = 1.0
    K_x = 1.0
    K_theta = 1.0

A scenario hands these tables up unvalidated (:func:`qpwash.scenario_values.baseline_tables`);
each baseline reads its own with :func:`table_overrides` into its parameters
(:func:`.lqr.lqr_parameters`, :func:`.classical.classical_parameters`), and
``qpwash compare`` does so before any work, so a bad table is a one-line
:class:`~qpwash.errors.ScenarioError` naming the file, the section and the key.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from .._util import did_you_mean
from ..errors import ScenarioError

__all__ = ["table_overrides"]

_VECTORS = {"Q": 2, "R": 2, "R_d": 3}
_INTEGERS = ("max_trials",)


def _keys(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _value(key: str, value: Any, where: str) -> Any:
    if key in _VECTORS:
        n = _VECTORS[key]
        if not isinstance(value, list) or len(value) != n:
            raise ScenarioError(f"{where} {key}: expected a list of {n} numbers, got {value!r}")
        return tuple(_value(f"{key}[{i}]", v, where) for i, v in enumerate(value))
    if key in _INTEGERS:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where} {key}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where} {key}: expected a number, got {type(value).__name__} {value!r}")
    if math.isnan(value):
        raise ScenarioError(f"{where} {key}: expected a number, got nan")
    return float(value)


def table_overrides(table: Mapping[str, Any], cls: type, section: str, source: str) -> dict[str, Any]:
    """The values of the scenario's ``[section]`` table for the fields of the dataclass ``cls``.

    Raises
    ------
    ScenarioError
        For a table that is not one, an unknown key (with the closest match) or
        a value of the wrong type; one line naming ``source``, the section and the key.
    """
    allowed = _keys(cls)
    where = f"{source}: [{section}]"
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table, got {type(table).__name__}")
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key not in allowed:
            raise ScenarioError(f"{source}: unknown key [{section}] {key!r}{did_you_mean(key, allowed)}")
        out[key] = _value(key, value, where)
    return out
