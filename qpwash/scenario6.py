"""Six-DOF scenario files: the same TOML format, grown.

A scenario is six-DOF when it says ``dof = 6`` or uses a key that only the
six-DOF format has (a per-DOF limit such as ``a_y_max``, six weights, a
per-axis ``[vestibular.roll]`` table, the ``random6`` builtin); every other
file is read exactly as before by :mod:`qpwash.scenario`.

.. code-block:: toml

    dof = 6
    dt = 0.01

    [trajectory]
    csv = "ride6.csv"           # header t and any of phi_dot, theta_dot, psi_dot, a_x, a_y, a_z
                                # (p, q, r accepted); a missing channel is zero
    # builtin = "random6"       # rate_rms, acc_rms, seed, bandwidth_hz; the 2-DOF builtins
                                # give a pitch-surge ride with the other channels zero

    [vestibular]
    preset = "reid-nahon"       # per axis: [vestibular.roll], .pitch, .yaw (canal parameters
    [vestibular.roll]           # tau_a, tau_1, tau_2, tau_L, G_s) and .x, .y, .z (otolith
    tau_1 = 6.1                 # parameters G_0, A_0, B_0, B_1)

    [simulator]
    preset = "eclipse-ii"       # Limits6 names: phi_dot_max .. psi_dot_max, a_x_max .. a_z_max,
    y_max = 0.03                # phi_max .. psi_max, v_x_max .. v_z_max, x_max .. z_max;
    a_max = 0.98                # a_max, v_max, d_max are aliases of a_x_max, v_x_max, x_max
    # hexapod = "generic"       # coupled leg limits (qpwash.hexapod presets), or a table:
    [simulator.hexapod]         # preset and any HexapodGeometry field; relinearise = K re-solves
    preset = "generic"          # up to K times about the solution while the exact legs exceed
    relinearise = 3             # their strokes (sequential QP); curvature = "auto" (default),
                                # "exact", "psd" or "off": the legs' curvature in the re-solves
    [simulator.cylinder]        # the Eclipse-II's x-y cylinder as an inscribed polygon
    radius = 0.0372
    sides = 16

    [weights]
    Q = [1, 1, 1, 1, 1, 1]      # [phi_dot, theta_dot, psi_dot, f_x, f_y, f_z] sensed
    R = [1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4]   # [phi_dot, theta_dot, psi_dot, a_x, a_y, a_z]
    # two values keep meaning the pitch-surge pair (the other axes then 1 and 1e-4)

Every error names the file and the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._util import did_you_mean
from .errors import InputError, ScenarioError
from .hexapod import HEXAPOD_PRESETS, HexapodGeometry
from .ride import Ride6, random_ride6, ride6_from_csv
from .scenario_values import BASELINE_SECTIONS, baseline_tables, freeze_weights, number, read_ride
from .simulator6 import LIMITS6_PRESETS, Limits6
from .vestibular6 import VESTIBULAR6_PRESETS, CanalParams, OtolithParams, Vestibular6

__all__ = ["CURVATURES", "Scenario6", "Workspace6", "is_six_dof", "scenario6_from_dict"]

CURVATURES = ("auto", "exact", "psd", "off")
"""How a hexapod's sequential QP carries the legs' curvature (:attr:`Workspace6.curvature`)."""

_LIMIT6_KEYS = tuple(f.name for f in dataclasses.fields(Limits6))
_HEXAPOD_KEYS = tuple(f.name for f in dataclasses.fields(HexapodGeometry))
_WORKSPACE_KEYS = ("hexapod", "cylinder")
_LIMIT_ALIASES = {"a_max": "a_x_max", "v_max": "v_x_max", "d_max": "x_max"}
_TWO_DOF_LIMITS = ("theta_dot_max", "theta_max", "head_offset", *_LIMIT_ALIASES)
_CANAL_KEYS = tuple(f.name for f in dataclasses.fields(CanalParams))
_OTOLITH_KEYS = tuple(f.name for f in dataclasses.fields(OtolithParams))
_AXES = {"roll": _CANAL_KEYS, "pitch": _CANAL_KEYS, "yaw": _CANAL_KEYS}
_AXES |= {"x": _OTOLITH_KEYS, "y": _OTOLITH_KEYS, "z": _OTOLITH_KEYS}
_RANDOM6_KEYS = ("seed", "rate_rms", "acc_rms", "bandwidth_hz")
_TOP_KEYS = ("dof", "dt", "name", "trajectory", "vestibular", "simulator", "weights", *BASELINE_SECTIONS)
DEFAULT_Q6 = (1.0,) * 6
DEFAULT_R6 = (1e-4,) * 6
_PAIR = (1, 3)  # two weights: the pitch-surge pair (theta_dot, a_x) / (q_hat, f_x_hat)


@dataclass(frozen=True)
class Workspace6:
    """Coupled workspace limits of a six-DOF scenario (:mod:`qpwash.workspace`).

    Parameters
    ----------
    hexapod
        Leg geometry whose strokes bound the pose, or ``None``.
    cylinder_radius
        Radius [m] of the x-y cylinder, or ``None``.
    cylinder_sides
        Sides of its inscribed polygon (even).
    relinearise
        Sequential-QP re-linearisations of the legs at most (0: the neutral linearisation only).
    curvature
        The legs' curvature in the sequential QP's re-solves, as a pose weight
        (:mod:`qpwash.pose_weight`, :mod:`qpwash.sqp`; where the form takes it):
        ``auto`` all of it, and its positive semidefinite part for a re-solve
        that does not end optimal; ``exact`` all of it (the QP may be
        nonconvex); ``psd`` its positive semidefinite part (convex QPs);
        ``off`` none (:data:`CURVATURES`).
    """

    hexapod: HexapodGeometry | None = None
    cylinder_radius: float | None = None
    cylinder_sides: int = 16
    relinearise: int = 0
    curvature: str = "auto"

    def __post_init__(self) -> None:
        if self.curvature not in CURVATURES:
            raise InputError(f"Workspace6 curvature must be one of {CURVATURES}, got {self.curvature!r}")


@dataclass(frozen=True, eq=False)
class Scenario6:
    """A validated six-DOF washout problem in physical terms (SI units).

    Parameters
    ----------
    ride
        The real motion, six channels.
    vestibular
        Per-axis vestibular parameters.
    limits
        Per-DOF limits and the head offset.
    Q
        Diagonal weight (6,) on the sensed ``[p, q, r, f_x, f_y, f_z]`` error, >= 0.
    R
        Diagonal weight (6,) on the input ``[phi_dot, theta_dot, psi_dot, a_x, a_y, a_z]``, >= 0.
    name
        Label used in reports.
    baselines
        Raw ``[lqr]`` and ``[classical]`` tables (applied per pair by the baselines).
    workspace
        Coupled workspace limits (hexapod legs, cylinder).
    source
        Where the scenario was read from (the file), for messages.
    """

    ride: Ride6
    vestibular: Vestibular6
    limits: Limits6
    Q: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_Q6))
    R: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_R6))
    name: str = "scenario"
    baselines: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    workspace: Workspace6 = field(default_factory=Workspace6)
    source: str = "<scenario>"

    def __post_init__(self) -> None:
        for label in ("Q", "R"):
            freeze_weights(self, label, np.array(getattr(self, label), dtype=float), 6)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return self.ride.dt

    @property
    def N(self) -> int:
        """Index of the last sample."""
        return self.ride.N

    def with_ride(self, ride: Ride6) -> Scenario6:
        """Return a copy of the scenario with another ride."""
        return dataclasses.replace(self, ride=ride)

    def shortened(self, duration: float) -> Scenario6:
        """The scenario on the first ``duration`` seconds of its ride (:meth:`qpwash.ride.Ride6.first`)."""
        return self.with_ride(self.ride.first(duration))


def is_six_dof(data: Mapping[str, Any]) -> bool:
    """Whether a parsed scenario mapping is a six-DOF scenario (see the module docstring)."""
    if "dof" in data:
        return bool(data["dof"] != 2)  # anything but 2 is validated (and refused) by the six-DOF reader
    simulator = data.get("simulator", {})
    if isinstance(simulator, Mapping) and any(
        (k in _LIMIT6_KEYS and k not in _TWO_DOF_LIMITS) or k in _WORKSPACE_KEYS for k in simulator
    ):
        return True
    vestibular = data.get("vestibular", {})
    if isinstance(vestibular, Mapping) and any(k in _AXES for k in vestibular):
        return True
    weights = data.get("weights", {})
    if isinstance(weights, Mapping) and any(
        isinstance(weights.get(k), list) and len(weights[k]) == 6 for k in ("Q", "R")
    ):
        return True
    trajectory = data.get("trajectory", {})
    return isinstance(trajectory, Mapping) and trajectory.get("builtin") == "random6"


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], label: str, where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{where}: unknown key {label}{key!r}{did_you_mean(key, allowed)}")


def _table(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: [{key}] must be a table, got {type(value).__name__}")
    return value


def scenario6_from_dict(
    data: Mapping[str, Any],
    *,
    base_dir: str | Path = ".",
    source: str = "<scenario>",
    default_name: str = "scenario",
) -> Scenario6:
    """Validate a parsed six-DOF scenario mapping into a :class:`Scenario6`."""
    where = source
    _check_keys(data, _TOP_KEYS, "", where)
    if "dof" in data and (isinstance(data["dof"], bool) or data["dof"] not in (2, 6)):
        raise ScenarioError(f"{where}: dof must be 2 or 6, got {data['dof']!r}")
    if "dt" not in data:
        raise ScenarioError(f"{where}: missing key 'dt' (sample period in s)")
    dt = number(data["dt"], f"{where}: dt")
    if dt <= 0:
        raise ScenarioError(f"{where}: dt must be > 0, got {dt}")
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise ScenarioError(f"{where}: name must be a string, got {name!r}")
    ride = _ride6(_table(data, "trajectory", where), dt, Path(base_dir), where)
    vestibular = _vestibular6(_table(data, "vestibular", where), where)
    simulator = _table(data, "simulator", where)
    limits = _limits6({k: v for k, v in simulator.items() if k not in _WORKSPACE_KEYS}, where)
    workspace = _workspace6(simulator, where)
    weights = _table(data, "weights", where)
    _check_keys(weights, ("Q", "R"), "[weights] ", where)
    Q = _weights6(weights.get("Q"), DEFAULT_Q6, f"{where}: [weights] Q")
    R = _weights6(weights.get("R"), DEFAULT_R6, f"{where}: [weights] R")
    baselines = baseline_tables(data, where)
    return Scenario6(
        ride=ride,
        vestibular=vestibular,
        limits=limits,
        Q=Q,
        R=R,
        name=name,
        baselines=baselines,
        workspace=workspace,
        source=source,
    )


def _weights6(value: Any, default: tuple[float, ...], where: str) -> NDArray[np.float64]:
    w = np.array(default)
    if value is None:
        return w
    if not isinstance(value, list) or len(value) not in (2, 6):
        raise ScenarioError(
            f"{where}: expected a list of 6 numbers (or 2: the pitch-surge pair), got {value!r}"
        )
    numbers = [number(v, where) for v in value]
    if len(numbers) == 2:
        w[list(_PAIR)] = numbers
    else:
        w[:] = numbers
    if np.any(w < 0):
        raise ScenarioError(f"{where}: weights must be >= 0, got {w.tolist()}")
    return w


def _ride6(table: Mapping[str, Any], dt: float, base_dir: Path, where: str) -> Ride6:
    if "csv" in table and "builtin" not in table:
        _check_keys(table, ("csv",), "[trajectory] ", where)
        csv = table["csv"]
        if not isinstance(csv, str):
            raise ScenarioError(f"{where}: [trajectory] csv: expected a path string, got {csv!r}")
        path = Path(csv)
        try:
            return ride6_from_csv(path if path.is_absolute() else base_dir / path, dt)
        except InputError as exc:
            raise ScenarioError(f"{where}: [trajectory] {exc}") from None
    if table.get("builtin") == "random6":
        _check_keys(table, ("builtin", "duration", *_RANDOM6_KEYS), "[trajectory] ", where)
        if "duration" not in table:
            raise ScenarioError(f"{where}: [trajectory] missing key 'duration' (s)")
        options: dict[str, Any] = {}
        for key in _RANDOM6_KEYS:
            if key not in table:
                continue
            if key == "seed":
                seed = table[key]
                if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                    raise ScenarioError(f"{where}: [trajectory] seed: expected an integer >= 0, got {seed!r}")
                options[key] = seed
            else:
                options[key] = number(table[key], f"{where}: [trajectory] {key}")
        try:
            return random_ride6(number(table["duration"], f"{where}: [trajectory] duration"), dt, **options)
        except InputError as exc:
            raise ScenarioError(f"{where}: [trajectory] {exc}") from None
    # Everything else is a 2-DOF ride (builtins, random, random-attitude): pitch-surge only.
    return Ride6.from_ride(read_ride(table, dt, base_dir, where))


def _vestibular6(table: Mapping[str, Any], where: str) -> Vestibular6:
    _check_keys(table, ("preset", *_AXES), "[vestibular] ", where)
    preset = table.get("preset", "telban-cardullo")
    if not isinstance(preset, str):
        raise ScenarioError(f"{where}: [vestibular] preset: expected a string, got {preset!r}")
    if preset not in VESTIBULAR6_PRESETS:
        raise ScenarioError(
            f"{where}: [vestibular] unknown preset {preset!r}{did_you_mean(preset, VESTIBULAR6_PRESETS)}"
        )
    model = VESTIBULAR6_PRESETS[preset]
    changes: dict[str, Any] = {}
    for axis, keys in _AXES.items():
        if axis not in table:
            continue
        sub = table[axis]
        if not isinstance(sub, Mapping):
            raise ScenarioError(f"{where}: [vestibular.{axis}] must be a table, got {type(sub).__name__}")
        _check_keys(sub, keys, f"[vestibular.{axis}] ", where)
        values = {k: number(v, f"{where}: [vestibular.{axis}] {k}") for k, v in sub.items()}
        try:
            changes[axis] = dataclasses.replace(getattr(model, axis), **values)
        except InputError as exc:
            raise ScenarioError(f"{where}: [vestibular.{axis}] {exc}") from None
    return dataclasses.replace(model, **changes) if changes else model


def _limits6(table: Mapping[str, Any], where: str) -> Limits6:
    _check_keys(table, ("preset", *_LIMIT6_KEYS, *_LIMIT_ALIASES), "[simulator] ", where)
    preset = table.get("preset", "eclipse-ii")
    if not isinstance(preset, str):
        raise ScenarioError(f"{where}: [simulator] preset: expected a string, got {preset!r}")
    if preset not in LIMITS6_PRESETS:
        raise ScenarioError(
            f"{where}: [simulator] unknown six-DOF preset {preset!r}{did_you_mean(preset, LIMITS6_PRESETS)}"
        )
    overrides: dict[str, float] = {}
    for key, value in table.items():
        if key == "preset":
            continue
        target = _LIMIT_ALIASES.get(key, key)
        if target in overrides:
            raise ScenarioError(f"{where}: [simulator] {key!r} and {target!r} set the same limit; give one")
        overrides[target] = number(value, f"{where}: [simulator] {key}", allow_inf=key != "head_offset")
    try:
        return dataclasses.replace(LIMITS6_PRESETS[preset], **overrides)
    except InputError as exc:
        raise ScenarioError(f"{where}: [simulator] {exc}") from None


def _workspace6(table: Mapping[str, Any], where: str) -> Workspace6:
    hexapod: HexapodGeometry | None = None
    relinearise = 0
    curvature = "auto"
    if "hexapod" in table:
        value = table["hexapod"]
        spec: Mapping[str, Any] = {"preset": value} if isinstance(value, str) else value
        if not isinstance(spec, Mapping):
            raise ScenarioError(
                f"{where}: [simulator] hexapod: expected a preset name or a table, got {value!r}"
            )
        _check_keys(
            spec, ("preset", "relinearise", "curvature", *_HEXAPOD_KEYS), "[simulator.hexapod] ", where
        )
        preset = spec.get("preset", "generic")
        if not isinstance(preset, str) or preset not in HEXAPOD_PRESETS:
            raise ScenarioError(
                f"{where}: [simulator.hexapod] unknown preset {preset!r}"
                f"{did_you_mean(str(preset), HEXAPOD_PRESETS)}"
            )
        values = {
            k: number(v, f"{where}: [simulator.hexapod] {k}")
            for k, v in spec.items()
            if k not in ("preset", "relinearise", "curvature")
        }
        try:
            hexapod = dataclasses.replace(HEXAPOD_PRESETS[preset], **values)
        except InputError as exc:
            raise ScenarioError(f"{where}: [simulator.hexapod] {exc}") from None
        relinearise = spec.get("relinearise", 0)
        if isinstance(relinearise, bool) or not isinstance(relinearise, int) or not 0 <= relinearise <= 100:
            raise ScenarioError(
                f"{where}: [simulator.hexapod] relinearise: expected an integer in 0..100, "
                f"got {relinearise!r}"
            )
        curvature = spec.get("curvature", "auto")
        if curvature not in CURVATURES:
            raise ScenarioError(
                f"{where}: [simulator.hexapod] curvature: expected one of {', '.join(CURVATURES)}, "
                f"got {curvature!r}{did_you_mean(str(curvature), CURVATURES)}"
            )
    radius: float | None = None
    sides = 16
    if "cylinder" in table:
        cyl = table["cylinder"]
        if not isinstance(cyl, Mapping):
            raise ScenarioError(f"{where}: [simulator.cylinder] must be a table (radius, sides)")
        _check_keys(cyl, ("radius", "sides"), "[simulator.cylinder] ", where)
        if "radius" not in cyl:
            raise ScenarioError(f"{where}: [simulator.cylinder] missing key 'radius' (m)")
        radius = number(cyl["radius"], f"{where}: [simulator.cylinder] radius")
        sides = cyl.get("sides", 16)
        if isinstance(sides, bool) or not isinstance(sides, int) or sides < 4 or sides % 2:
            raise ScenarioError(
                f"{where}: [simulator.cylinder] sides: expected an even integer >= 4, got {sides!r}"
            )
        if not radius > 0:
            raise ScenarioError(f"{where}: [simulator.cylinder] radius must be > 0, got {radius}")
    return Workspace6(
        hexapod=hexapod,
        cylinder_radius=radius,
        cylinder_sides=sides,
        relinearise=relinearise,
        curvature=curvature,
    )
