"""fftcg's memory (issue 11, part 4): state-space products, released spectra, lean judge."""

import tracemalloc
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import get_backend
from qpwash.solvers.ipm.loop import Settings, solve
from qpwash.solvers.ipm.structure import Stages

import qpwash.pipeline as pipeline
from qpwash.certificate import cost_and_gradient
from qpwash.forms import operator_form
from qpwash.forms.operator import ToeplitzFFT, state_space_gradient, state_space_hessian
from qpwash.forms.standard import standard_form
from qpwash.problem import build_problem

from .conftest import make_scenario


def _form(duration: float = 20.0, head_offset: float = 0.5):
    scenario = make_scenario(
        trajectory={"builtin": "random", "duration": duration, "seed": 3},
        simulator={"head_offset": head_offset},
    )
    return operator_form(build_problem(scenario))


@pytest.mark.parametrize("head_offset", [0.0, 1.0])
def test_state_space_products_match_the_fft_products(head_offset: float) -> None:
    op = _form(head_offset=head_offset)
    x = np.random.default_rng(0).standard_normal(op.n_var)
    h_fft, k_fft, kt_fft = op.H.matvec(x), op.K.matvec(x), op.K.rmatvec(x)
    h_ss = state_space_hessian(op, x).reshape(-1)
    op.toeplitz.release()
    assert op.toeplitz.released and not op.toeplitz.spectra
    for fft, ss in (
        (h_fft, h_ss),
        (h_fft, op.H.matvec(x)),
        (k_fft, op.K.matvec(x)),
        (kt_fft, op.K.rmatvec(x)),
    ):
        assert np.max(np.abs(ss - fft)) <= 1e-13 * np.max(np.abs(fft))
    # After release, H is the recursion itself (bit for bit).
    np.testing.assert_array_equal(op.H.matvec(x), h_ss)


@pytest.mark.parametrize("window", [False, True])
def test_state_space_gradient_is_the_cost_gradient(window: bool) -> None:
    """``H u + c`` from the sensation error itself: the judge's compensated gradient, and the form's to rounding."""
    scenario = make_scenario(trajectory={"builtin": "random", "duration": 20.0, "seed": 3})
    problem = build_problem(scenario)
    if window:  # a window from a vestibular error state (its free response is in c)
        x0 = np.random.default_rng(2).standard_normal(problem.model.A.shape[0])
        problem = problem.window(problem.u_a, x0=x0)
    op = operator_form(problem)
    u = 0.1 * np.random.default_rng(4).standard_normal((op.n_samples, 2))
    grad = state_space_gradient(op, u)
    _, judged, _, _ = cost_and_gradient(problem, u)
    assert np.max(np.abs(grad - judged)) <= 1e-14 * np.max(np.abs(judged))
    form = op.H.matvec(u.reshape(-1)).reshape(-1, 2) + op.c.reshape(-1, 2)
    assert np.max(np.abs(grad - form)) <= 1e-9 * np.max(np.abs(judged))


def test_release_needs_the_model() -> None:
    T = ToeplitzFFT(np.ones((8, 2, 2)))
    with pytest.raises(ValueError, match="state-space"):
        T.release()


def test_operator_rows_by_blocks_are_the_rows() -> None:
    op = _form(duration=3.0)
    qp = standard_form(op)
    x = np.random.default_rng(1).standard_normal(op.n_var)
    gx, h = qp.G @ x, qp.array("h")
    for start, block, h_block in qp.G.blocks(x):
        np.testing.assert_array_equal(block, gx[start : start + block.size])
        np.testing.assert_array_equal(h_block, h[start : start + block.size])


def test_pipeline_releases_the_spectra_for_fftcg_only(monkeypatch: pytest.MonkeyPatch) -> None:
    assert not get_backend("fftcg").fft_spectra and not get_backend("fftcg_stored").fft_spectra
    assert get_backend("paper-cg").fft_spectra
    forms: list[Any] = []
    build = pipeline.build_form

    def keep(*args, **kwargs):
        forms.append(build(*args, **kwargs))
        return forms[-1]

    monkeypatch.setattr(pipeline, "build_form", keep)
    scenario = make_scenario(trajectory={"builtin": "random", "duration": 4.0, "seed": 1})
    outcome = pipeline.solve(scenario, "fftcg", "operator", "mid")
    assert str(outcome.status) == "optimal" and forms[-1].toeplitz.released
    pipeline.solve(scenario, "paper-cg", "operator", "low")
    assert not forms[-1].toeplitz.released


def test_fftcg_peak_memory_per_sample() -> None:
    """The solve's own arrays (traced by numpy): u, 2 x 4 multipliers (the Eclipse-II's limited
    channels), the residual and two directions (16 doubles a sample), then the multipliers in the
    form's layout (8 more, the iterate's freed), and the factor's checkpoints; no FFT buffer
    (20 doubles a sample before issue 11, part 4, pocketfft's own buffers not counted)."""
    op = _form(duration=200.0)
    n = op.n_samples
    settings = Settings(eps=1e-9, segment=256)
    solve(Stages.of_pair(_form(duration=1.0)), settings)  # compiled before the count
    tracemalloc.start()
    try:
        result = solve(Stages.of_pair(op), settings)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert result.status == "optimal"
    assert peak / n <= 150, f"{peak / n:.1f} bytes per sample"
