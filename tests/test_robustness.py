"""The differential harness (experiments/robustness/robustness.py) on a fast seeded subset, and its bookkeeping."""

from __future__ import annotations

import importlib.util
import math
import sys
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np
import pandas as pd
import pytest

from qpwash.pipeline import solve
from qpwash.scenario import load_scenario, scenario_from_dict

from .reference import certified_reference

ROOT = Path(__file__).resolve().parents[1]


def harness() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "robustness", ROOT / "experiments" / "robustness" / "robustness.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["robustness"] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("seed", range(11, 19))
def test_fftcg_agrees_with_the_certified_reference_on_random_scenarios(seed: int) -> None:
    rob = harness()
    data = rob.draw_scenario(np.random.default_rng(seed), 200, 800)
    scenario = scenario_from_dict(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = certified_reference(scenario, "high", rel=1e-6)
    for name in rob.FFTCG:
        outcome = solve(scenario, name, "operator", "high")
        assert outcome.status == "optimal", (name, data, outcome.message)
        assert outcome.trajectory is not None
        reference.assert_matches(outcome.trajectory.cost, outcome.certificate, 1e-6, (name, data))


def test_draws_cover_the_parameter_ranges() -> None:
    rob = harness()
    rng = np.random.default_rng(0)
    draws = [rob.draw_scenario(rng, 1000, 20000) for _ in range(200)]
    dts = [d["dt"] for d in draws]
    assert 0.005 <= min(dts) and max(dts) <= 0.02
    Ns = [round(d["trajectory"]["duration"] / d["dt"]) for d in draws]
    assert 1000 <= min(Ns) and max(Ns) <= 20000
    assert {d["trajectory"]["builtin"] for d in draws} >= {"random", "random-attitude", "doublet-pitch"}
    assert {d["vestibular"]["preset"] for d in draws} == {"telban-cardullo", "reid-nahon"}
    assert any(math.isinf(d["simulator"]["d_max"]) for d in draws)
    offsets = [d["simulator"]["head_offset"] for d in draws]
    assert 0.0 <= min(offsets) and max(offsets) <= 1.5
    q = np.log10([d["weights"]["Q"][0] for d in draws])
    assert q.max() - q.min() > 2.5  # about three decades


def test_agreement_flags_what_it_should() -> None:
    rob = harness()
    rows = [
        # a: all agree; b: fftcg not optimal where PIQP is; c: fftcg 1e-5 off; d: no reference optimal.
        ("a", "fftcg", "optimal", 100.0, 0.0),
        ("a", "fftcg_stored", "optimal", 100.0 * (1 + 1e-9), 0.0),
        ("a", "piqp", "optimal", 100.0, 1e-12),
        ("b", "fftcg", "inaccurate", 120.0, 0.0),
        ("b", "piqp", "optimal", 100.0, 0.0),
        ("c", "fftcg", "optimal", 100.0 * (1 + 1e-5), 0.0),
        ("c", "clarabel", "optimal", 100.0, 0.0),
        ("d", "fftcg", "optimal", 50.0, 0.0),
        ("d", "piqp", "max_iter", 40.0, 0.1),
    ]
    table = pd.DataFrame(rows, columns=["case", "solver", "status", "cost", "excess_rel"])
    judged = rob.agreement(table)
    flagged = set(judged.loc[judged["flag"], ["case", "solver"]].itertuples(index=False, name=None))
    assert flagged == {("b", "fftcg"), ("c", "fftcg")}
    # The best of d is fftcg's answer: PIQP's lower cost violates a limit and is not optimal.
    assert judged.loc[judged["case"] == "d", "best_cost"].tolist() == [50.0, 50.0]


def test_a_written_case_reproduces_the_scenario(tmp_path: Path) -> None:
    rob = harness()
    data = rob.draw_scenario(np.random.default_rng(5), 300, 400)
    data["simulator"]["v_max"] = math.inf
    path = tmp_path / "cases" / "c.toml"
    rob.write_case(path, data, "a note\nover two lines")
    loaded = load_scenario(path)
    direct = scenario_from_dict(data)
    np.testing.assert_array_equal(loaded.ride.u, direct.ride.u)
    assert loaded.limits == direct.limits and loaded.vestibular == direct.vestibular
    np.testing.assert_array_equal(loaded.Q, direct.Q)
    assert path.read_text().startswith("# a note\n# over two lines\n")
