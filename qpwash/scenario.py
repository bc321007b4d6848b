"""Scenario files: one washout problem described in TOML.

.. code-block:: toml

    dt = 0.01                       # sample period [s]

    [trajectory]                    # the real motion u_a
    builtin = "doublet-pitch"       # or "surge-ramp", "pitch-surge", "random", "random-attitude"
    duration = 4.0                  # [s]
    # csv = "ride.csv"              # instead of builtin: header t,theta_dot,a_x

    [vestibular]
    preset = "telban-cardullo"      # or "reid-nahon"; any parameter may be overridden

    [simulator]
    preset = "eclipse-ii"           # any limit may be overridden, inf allowed

    [weights]
    Q = [1.0, 1.0]                  # weight on the sensation error [q_hat, a_hat]
    R = [1e-4, 1e-4]                # weight on the simulator input [theta_dot, a_x]

Relative paths are relative to the scenario file. Every error names the file
and the key. A file with ``dof = 6`` or a key only six-DOF scenarios have is
read by :mod:`qpwash.scenario6` instead (the same format, grown).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._util import did_you_mean
from .errors import InputError, ScenarioError
from .ride import Ride
from .scenario6 import Scenario6, is_six_dof, scenario6_from_dict
from .scenario_values import BASELINE_SECTIONS, RIDE_KEYS, baseline_tables, freeze_weights, number, read_ride
from .simulator import SimulatorLimits, simulator_preset
from .vestibular import VestibularModel, vestibular_preset

__all__ = ["Scenario", "load_scenario", "scenario_from_dict"]

_VESTIBULAR_KEYS = tuple(f.name for f in dataclasses.fields(VestibularModel))
_SIMULATOR_KEYS = tuple(f.name for f in dataclasses.fields(SimulatorLimits))
_SCHEMA: dict[str, tuple[str, ...]] = {
    "": ("dof", "dt", "name", "trajectory", "vestibular", "simulator", "weights", *BASELINE_SECTIONS),
    "trajectory": RIDE_KEYS,
    "vestibular": ("preset", *_VESTIBULAR_KEYS),
    "simulator": ("preset", *_SIMULATOR_KEYS),
    "weights": ("Q", "R"),
}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated washout problem in physical terms (SI units).

    Parameters
    ----------
    ride
        The real motion ``u_a`` (carries ``dt``).
    vestibular
        Vestibular model parameters.
    limits
        Simulator limits and head offset.
    Q
        Diagonal weight on the sensation error ``[q_hat, a_hat]``, >= 0.
    R
        Diagonal weight on the simulator input ``[theta_dot, a_x]``, >= 0.
    name
        Label used in reports.
    baselines
        Raw ``[lqr]`` and ``[classical]`` tables, validated by the baselines.
    source
        Where the scenario was read from (the file), for messages.
    """

    ride: Ride
    vestibular: VestibularModel
    limits: SimulatorLimits
    Q: NDArray[np.float64] = field(default_factory=lambda: np.ones(2))
    R: NDArray[np.float64] = field(default_factory=lambda: np.full(2, 1e-4))
    name: str = "scenario"
    baselines: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    source: str = "<scenario>"

    def __post_init__(self) -> None:
        for label in ("Q", "R"):
            freeze_weights(self, label, np.asarray(getattr(self, label), dtype=float), 2)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return self.ride.dt

    @property
    def N(self) -> int:
        """Index of the last sample."""
        return self.ride.N

    def with_ride(self, ride: Ride) -> Scenario:
        """Return a copy of the scenario with another ride."""
        return dataclasses.replace(self, ride=ride)

    def shortened(self, duration: float) -> Scenario:
        """The scenario on the first ``duration`` seconds of its ride (:meth:`qpwash.ride.Ride.first`)."""
        return self.with_ride(self.ride.first(duration))


def load_scenario(path: str | Path) -> Scenario | Scenario6:
    """Read and validate a scenario TOML file (a :class:`Scenario`, or a :class:`Scenario6`).

    Raises
    ------
    ScenarioError
        With a one-line message naming the file and the key or line.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None
    return scenario_from_dict(data, base_dir=path.parent, source=str(path), default_name=path.stem)


def _check_keys(table: Mapping[str, Any], section: str, where: str) -> None:
    allowed = _SCHEMA[section]
    for key in table:
        if key not in allowed:
            label = f"[{section}] " if section else ""
            raise ScenarioError(f"{where}: unknown key {label}{key!r}{did_you_mean(key, allowed)}")


def _table(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: [{key}] must be a table, got {type(value).__name__}")
    _check_keys(value, key, where)
    return value


def scenario_from_dict(
    data: Mapping[str, Any],
    *,
    base_dir: str | Path = ".",
    source: str = "<scenario>",
    default_name: str = "scenario",
) -> Scenario | Scenario6:
    """Validate a parsed scenario mapping (the TOML content) into a :class:`Scenario`.

    A six-DOF mapping (:func:`qpwash.scenario6.is_six_dof`) gives a
    :class:`~qpwash.scenario6.Scenario6`.
    """
    if is_six_dof(data):
        return scenario6_from_dict(data, base_dir=base_dir, source=source, default_name=default_name)
    where = source
    _check_keys(data, "", where)
    if "dt" not in data:
        raise ScenarioError(f"{where}: missing key 'dt' (sample period in s)")
    dt = number(data["dt"], f"{where}: dt")
    if dt <= 0:
        raise ScenarioError(f"{where}: dt must be > 0, got {dt}")
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise ScenarioError(f"{where}: name must be a string, got {name!r}")

    ride = read_ride(_table(data, "trajectory", where), dt, Path(base_dir), where)
    vestibular = _vestibular(_table(data, "vestibular", where), where)
    limits = _simulator(_table(data, "simulator", where), where)
    weights = _table(data, "weights", where)
    Q = _weight(weights.get("Q", [1.0, 1.0]), f"{where}: [weights] Q")
    R = _weight(weights.get("R", [1e-4, 1e-4]), f"{where}: [weights] R")
    baselines = baseline_tables(data, where)
    return Scenario(
        ride=ride,
        vestibular=vestibular,
        limits=limits,
        Q=Q,
        R=R,
        name=name,
        baselines=baselines,
        source=source,
    )


def _weight(value: Any, where: str) -> NDArray[np.float64]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where}: expected a list of 2 numbers, got {value!r}")
    w = np.array([number(v, where) for v in value])
    if np.any(w < 0):
        raise ScenarioError(f"{where}: weights must be >= 0, got {w.tolist()}")
    return w


def _vestibular(table: Mapping[str, Any], where: str) -> VestibularModel:
    preset = table.get("preset", "telban-cardullo")
    if not isinstance(preset, str):
        raise ScenarioError(f"{where}: [vestibular] preset: expected a string, got {preset!r}")
    try:
        base = vestibular_preset(preset)
        overrides = {k: number(v, f"{where}: [vestibular] {k}") for k, v in table.items() if k != "preset"}
        return dataclasses.replace(base, **overrides)
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError(f"{where}: [vestibular] {exc}") from None


def _simulator(table: Mapping[str, Any], where: str) -> SimulatorLimits:
    preset = table.get("preset", "eclipse-ii")
    if not isinstance(preset, str):
        raise ScenarioError(f"{where}: [simulator] preset: expected a string, got {preset!r}")
    try:
        base = simulator_preset(preset)
        overrides = {
            k: number(v, f"{where}: [simulator] {k}", allow_inf=k != "head_offset")
            for k, v in table.items()
            if k != "preset"
        }
        return dataclasses.replace(base, **overrides)
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError(f"{where}: [simulator] {exc}") from None
