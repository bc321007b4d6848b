"""The scenario's ``[lqr]`` and ``[classical]`` tables: keys, types, ranges.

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

:func:`check_baseline_tables` is called by :func:`qpwash.scenario.scenario_from_dict`,
so a bad table is a one-line :class:`~qpwash.errors.ScenarioError` naming the
file, the section and the key, whatever command reads the scenario.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from .._util import did_you_mean
from ..errors import InputError, ScenarioError
from ..scenario import Scenario
from ..simulator import SimulatorLimits
from .classical import ClassicalParameters
from .lqr import LQRParameters

__all__ = ["check_baseline_tables", "classical_parameters", "lqr_parameters"]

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


def _overrides(table: Mapping[str, Any], cls: type, section: str, source: str) -> dict[str, Any]:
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


def _lqr(table: Mapping[str, Any], Q: Any, limits: SimulatorLimits, source: str) -> LQRParameters:
    overrides = _overrides(table, LQRParameters, "lqr", source)
    try:
        return LQRParameters.for_limits(overrides.pop("Q", Q), limits, **overrides)
    except InputError as exc:
        hint = ""
        if ("'R'" in str(exc) and "R" not in overrides) or ("'R_d'" in str(exc) and "R_d" not in overrides):
            hint = " (the default is 1/limit^2 and a limit is infinite: set it in [lqr])"
        raise ScenarioError(f"{source}: [lqr] {exc}{hint}") from None


def _classical(table: Mapping[str, Any], source: str) -> ClassicalParameters:
    overrides = _overrides(table, ClassicalParameters, "classical", source)
    try:
        return ClassicalParameters(**overrides)
    except InputError as exc:
        raise ScenarioError(f"{source}: [classical] {exc}") from None


def check_baseline_tables(
    baselines: Mapping[str, Mapping[str, Any]], Q: Any, limits: SimulatorLimits, source: str
) -> None:
    """Validate the raw ``[lqr]`` and ``[classical]`` tables of a scenario.

    Raises
    ------
    ScenarioError
        For an unknown key (with the closest match), a wrong type or a value
        out of range; one line naming ``source``, the section and the key.
    """
    if "lqr" in baselines:
        _lqr(baselines["lqr"], Q, limits, source)
    if "classical" in baselines:
        _classical(baselines["classical"], source)


def lqr_parameters(scenario: Scenario) -> LQRParameters:
    """The scenario's LQR parameters: ``[lqr]`` over the limit-normalised defaults."""
    return _lqr(scenario.baselines.get("lqr", {}), scenario.Q, scenario.limits, scenario.name)


def classical_parameters(scenario: Scenario) -> ClassicalParameters:
    """The scenario's classical-washout parameters: ``[classical]`` over the defaults."""
    return _classical(scenario.baselines.get("classical", {}), scenario.name)
