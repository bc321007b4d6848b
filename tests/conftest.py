"""Shared fixtures: small scenarios built from dictionaries."""

from __future__ import annotations

import copy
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
