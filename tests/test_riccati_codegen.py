"""The generated kernels (Riccati passes of both code shapes, the gradient) against dense references."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from qpwash.solvers.ipm import codegen, gen_gradient, gen_riccati
from qpwash.solvers.ipm.loop import stages_of
from qpwash.solvers.ipm.riccati import RiccatiFactor, StageModel, augmented_model, stage_model
from qpwash.solvers.ipm.structure import KINEMATIC

from qpwash.forms import build_form, operator_form
from qpwash.forms.operator import state_space_gradient
from qpwash.problem import build_problem
from qpwash.scenario import scenario_from_dict

from .conftest import make_scenario
from .test_fftcg_coupled import BINDING, problem_of, scenario


def _pair_model(kinematic: tuple[str, ...], head_offset: float) -> StageModel:
    problem = build_problem(
        make_scenario(
            trajectory={"builtin": "random", "duration": 1.0, "seed": 3},
            simulator={"head_offset": head_offset},
        )
    )
    m = problem.model
    Aa, Ba, Ca, Da = augmented_model(m.A, m.B, m.C, m.D, problem.dt, kinematic)
    return StageModel.of_pair((Aa, Ba, Ca, Da), 2.0 * problem.Q, Aa.shape[0] - m.A.shape[0])


def _coupled_model() -> StageModel:
    form = build_form(
        problem_of(scenario(0.4, preset="telban-cardullo", head_offset=0.6, hexapod=BINDING)), "operator"
    )
    return stage_model(stages_of(form))


MODELS = {
    **{
        f"pair {k} {h}": (lambda k=k, h=h: _pair_model(k, h))
        for k in (KINEMATIC, ("v", "d"), ("theta",), ())
        for h in (0.0, 0.9)
    },
    "coupled pairs": _coupled_model,
}


def _dense(model: StageModel, w_state: np.ndarray, d_in: np.ndarray, P: np.ndarray, r: np.ndarray):
    """The backward Riccati and affine passes in dense numpy: the reference of the generated ones."""
    A, B = np.zeros_like(model.A), np.zeros_like(model.B)
    pat = model.pattern
    A[tuple(np.array(pat.a).T)] = model.a
    B[tuple(np.array(pat.b).T)] = model.b
    n, nz = d_in.shape[0], A.shape[0]
    gains, Gs, out, p = (
        np.empty((n, model.m, nz)),
        np.empty((n, model.m, model.m)),
        np.empty_like(r),
        np.zeros(nz),
    )
    for k in range(n - 1, -1, -1):
        G = model.Ry + np.diag(d_in[k]) + B.T @ P @ B
        H = model.Sy + B.T @ P @ A
        K = np.linalg.solve(G, H)
        h = -r[k] + B.T @ p
        out[k] = np.linalg.solve(G, h)
        p = A.T @ p - K.T @ h
        P = model.Qy + A.T @ P @ A - H.T @ K
        for (i, j), w in zip(pat.w, w_state[k], strict=True):
            P[i, j] += w
            if i != j:
                P[j, i] += w
        gains[k], Gs[k] = K, G
    z, u = np.zeros(nz), np.empty_like(r)
    for k in range(n):
        u[k] = -out[k] - gains[k] @ z
        z = A @ z + B @ u[k]
    return P, gains, Gs, out, p, u


@pytest.mark.parametrize("name", sorted(MODELS))
def test_generated_passes_equal_a_dense_recursion(name: str) -> None:
    model = MODELS[name]()
    pat, nz, m, n = model.pattern, model.n_z, model.m, 40
    assert pat.scalar == (name != "coupled pairs")
    rng = np.random.default_rng(0)
    w_state = 10.0 ** rng.uniform(-2, 3, (n, len(pat.w)))
    d_in = 10.0 ** rng.uniform(-2, 2, (n, m))
    r = rng.standard_normal((n, m))
    P0 = np.diag(rng.uniform(0, 1, nz))
    kern = gen_riccati.kernels(pat)
    P, p, out = P0.copy(), np.zeros(nz), np.empty((n, m))
    gains, gmats = np.empty((n, m, nz)), np.empty((n, gen_riccati.n_gmats(pat)))
    kern.factor(
        model.a,
        model.b,
        model.Qy,
        model.Sy,
        model.Ry,
        w_state,
        d_in,
        0,
        n,
        P,
        gains,
        gmats,
        True,
        True,
        r,
        out,
        p,
    )
    ref_P, ref_gains, ref_G, ref_out, ref_p, ref_u = _dense(model, w_state, d_in, P0.copy(), r)
    for got, ref in ((P, ref_P), (gains, ref_gains), (out, ref_out), (p, ref_p)):
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    assert np.array_equal(P, P.T)  # P stays exactly symmetric
    if pat.scalar:
        G = np.stack([gmats[:, [0, 1]], gmats[:, [1, 2]]], axis=1)
    else:
        L = np.zeros((n, m, m))
        L[:, *np.tril_indices(m)] = gmats
        G = L @ np.transpose(L, (0, 2, 1))
    np.testing.assert_allclose(G, ref_G, rtol=1e-9)
    # The stored gains through the backward affine pass and the forward sweep.
    p2, out2, z = np.zeros(nz), np.empty((n, m)), np.zeros(nz)
    kern.backward(model.a, model.b, gains, gmats, 0, n, r, out2, p2)
    np.testing.assert_allclose(out2, ref_out, rtol=0, atol=1e-9 * np.max(np.abs(ref_out)))
    kern.forward(model.a, model.b, gains, 0, n, out2, z)
    np.testing.assert_allclose(out2, ref_u, rtol=0, atol=1e-9 * np.max(np.abs(ref_u)))


def test_kernels_are_written_once_and_reused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pattern = _pair_model(("theta",), 0.3).pattern
    monkeypatch.setenv("QPWASH_CODEGEN_DIR", str(tmp_path))
    monkeypatch.setattr(codegen, "_LOADED", {})
    gen_riccati.kernels.cache_clear()
    first = gen_riccati.kernels(pattern)
    written = list(tmp_path.glob("riccati_*.py"))
    assert len(written) == 1 and written[0].read_text() == gen_riccati.source(pattern)
    assert gen_riccati.kernels(pattern).factor is first.factor
    other = pattern._replace(w=())
    assert gen_riccati.source(other) != gen_riccati.source(pattern)


@pytest.mark.parametrize("head_offset", [0.0, 1.2])
@pytest.mark.parametrize("start", [False, True])
def test_generated_gradient_is_the_generic_one_bit_for_bit(head_offset: float, start: bool) -> None:
    problem = build_problem(
        make_scenario(
            trajectory={"builtin": "random", "duration": 3.0, "seed": 5},
            simulator={"head_offset": head_offset},
        )
    )
    rng = np.random.default_rng(4)
    if start:  # a receding-horizon window: the free response of x0 is in the gradient
        problem = problem.window(problem.u_a[:120], x0=0.1 * rng.standard_normal(problem.model.A.shape[0]))
    op = operator_form(problem)
    u = 0.3 * rng.standard_normal((op.n_samples, 2))
    expected = state_space_gradient(op, u)
    assert np.array_equal(gen_gradient.gradient(op, u, np.empty_like(u)), expected)
    assert not np.array_equal(gen_gradient.gradient(op, 1.001 * u, np.empty_like(u)), expected)
    # A pair in the columns 2, 3 of a stage-major iterate of two pairs: its columns only.
    wide = np.ascontiguousarray(np.column_stack([rng.standard_normal(u.shape), u]))
    out = np.zeros_like(wide)
    gen_gradient.gradient(op, wide, out, 2)
    assert np.array_equal(out[:, 2:], expected) and not np.any(out[:, :2])


def test_the_gradient_of_a_model_given_as_views_is_looked_up_not_rebuilt() -> None:
    # A coupled window's pair forms carry (A, B) as views of a larger matrix: the contiguous copies
    # and the pattern's masks were made again at every call (3332 of 3335 calls on 1 s of the c1722
    # hexapod ride), costing more than the compiled gradient itself. Now one entry per model.
    problem = build_problem(make_scenario(trajectory={"builtin": "random", "duration": 2.0, "seed": 5}))
    op = operator_form(problem)
    A, B, C, D = op.state_space
    wide = np.zeros((A.shape[0], A.shape[1] + B.shape[1] + 1))
    wide[:, : A.shape[1]], wide[:, A.shape[1] : -1] = A, B
    views = (wide[:, : A.shape[1]], wide[:, A.shape[1] : -1], C, D)
    assert not views[0].flags["C_CONTIGUOUS"] and not views[1].flags["C_CONTIGUOUS"]
    keep = ("n_samples", "x0", "u_a", "Q", "R")
    viewed = SimpleNamespace(state_space=views, **{name: getattr(op, name) for name in keep})
    u = 0.2 * np.random.default_rng(1).standard_normal((op.n_samples, 2))
    expected = state_space_gradient(op, u)
    first = gen_gradient._kernel(views)
    assert np.array_equal(gen_gradient.gradient(viewed, u, np.empty_like(u)), expected)
    assert all(x is y for x, y in zip(gen_gradient._kernel(views), first, strict=True))


@pytest.mark.parametrize("segment", [1, 37, 64])
@pytest.mark.parametrize("coupled", [False, True])
def test_segmented_solves_in_a_row_equal_the_stored_factor(segment: int, coupled: bool) -> None:
    # The gain buffer is reused where a pass ends on the segment the next one starts with.
    if coupled:
        model, n = _coupled_model(), 100
    else:
        problem = build_problem(make_scenario(trajectory={"builtin": "random", "duration": 5.0, "seed": 2}))
        m, n = problem.model, problem.n
        model = StageModel.of_pair(augmented_model(m.A, m.B, m.C, m.D, problem.dt), 2 * problem.Q, 3)
    rng = np.random.default_rng(0)
    d_in, w_state = 2e-4 + rng.random((n, model.m)), rng.random((n, len(model.pattern.w)))
    w_state[0] = 0.0
    r1, r2 = rng.standard_normal((n, model.m)), rng.standard_normal((n, model.m))
    stored = RiccatiFactor(model, d_in, w_state)
    seg = RiccatiFactor(model, d_in, w_state, segment=segment, rhs=r1)
    answers = (seg.first_solution(), seg.solve(r2), seg.solve(r1), seg.solve(r2))
    expected = (stored.solve(r1), stored.solve(r2), stored.solve(r1), stored.solve(r2))
    for x, ref in zip(answers, expected, strict=True):
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_a_six_dof_scenario_is_one_structure_of_its_coupled_pairs() -> None:
    sc = scenario_from_dict(
        {
            "dof": 6,
            "dt": 0.01,
            "trajectory": {"builtin": "random6", "duration": 0.2, "seed": 0},
            "vestibular": {"preset": "reid-nahon"},
            "simulator": {"preset": "eclipse-ii", "hexapod": "generic"},
        }
    )
    from qpwash.sixdof import build_problem6

    stages = stages_of(build_form(build_problem6(sc), "operator"))
    model = stage_model(stages)
    assert len(stages.pairs) == 3 and (model.n_z, model.m) == (33, 6) and not model.pattern.scalar
    assert len(stages.rows.pose) == 6 and stages.n_coupled == 6
