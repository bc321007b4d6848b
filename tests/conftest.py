"""Shared fixtures: small scenarios built from dictionaries."""

from __future__ import annotations

import copy
import inspect
import warnings
from typing import Any

import pytest

from qpwash.scenario import Scenario, scenario_from_dict

BASE: dict[str, Any] = {
    "dt": 0.01,
    "trajectory": {"builtin": "pitch-surge", "duration": 4.0},
    "vestibular": {"preset": "telban-cardullo"},
    "simulator": {"preset": "eclipse-ii"},
    "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
}


def make_scenario(**sections: Any) -> Scenario:
    """BASE with some sections updated (a value of None removes the key)."""
    data = copy.deepcopy(BASE)
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return scenario_from_dict(data)


@pytest.fixture(autouse=True)
def _quiet_solver_warnings() -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


def _solves_with_piqp(item: pytest.Item) -> bool:
    """Whether a test solves with PIQP: PIQP in its parameters, or named in its body or its reference."""
    if "piqp" in item.name.lower():
        return True
    function = getattr(item, "function", None)
    try:
        source = inspect.getsource(function) if function is not None else ""
    except (OSError, TypeError):
        return False
    return "piqp" in source.lower() or "certified_" in source or "reference(" in source


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``piqp`` the tests that solve with PIQP, as the subject or as a reference.

    CI runs them again on each other PIQP build the CPU runs (``-m "piqp and not slow"``
    with ``QPWASH_PIQP_BUILD``): PIQP's path differs between its builds.
    """
    for item in items:
        if _solves_with_piqp(item):
            item.add_marker(pytest.mark.piqp)
