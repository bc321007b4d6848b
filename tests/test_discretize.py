import numpy as np
import pytest
from scipy import signal

from qpwash.discretize import discretize
from qpwash.forms.condensed import toeplitz_K
from qpwash.vestibular import vestibular_preset


@pytest.fixture(params=[("telban-cardullo", 0.0, 0.01), ("reid-nahon", 0.8, 0.02)])
def model(request):
    preset, head, dt = request.param
    return discretize(vestibular_preset(preset), dt, head)


def test_zoh_matches_matrix_exponential(model) -> None:
    # Independent ZOH: expm of the augmented matrix [[A, B], [0, 0]] dt.
    from scipy.linalg import expm

    m = vestibular_preset("telban-cardullo") if model.dt == 0.01 else vestibular_preset("reid-nahon")
    A, B, _, _ = m.state_space(0.0 if model.dt == 0.01 else 0.8)
    aug = np.zeros((10, 10))
    aug[:8, :8] = A
    aug[:8, 8:] = B
    E = expm(aug * model.dt)
    np.testing.assert_allclose(model.A, E[:8, :8], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.B, E[:8, 8:], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 7, 2048, 2049, 5000])
def test_markov_parameters_match_direct_powers(model, n: int) -> None:
    h = model.markov_parameters(n)
    assert h.shape == (n, 2, 2)
    np.testing.assert_array_equal(h[0], model.D)
    x = model.B.copy()
    ref = np.empty((n, 2, 2))
    ref[0] = model.D
    for k in range(1, n):
        ref[k] = model.C @ x
        x = model.A @ x
    np.testing.assert_allclose(h, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_simulation_matches_toeplitz_product(model) -> None:
    n = 600
    rng = np.random.default_rng(3)
    u = rng.standard_normal((n, 2))
    K = toeplitz_K(model.markov_parameters(n))
    y_markov = (K @ u.reshape(-1)).reshape(n, 2)
    y_sim = model.simulate(u)
    np.testing.assert_allclose(y_sim, y_markov, rtol=1e-8, atol=1e-9 * np.abs(y_markov).max())


def test_simulation_matches_scipy_dlsim(model) -> None:
    n = 300
    u = np.random.default_rng(4).standard_normal((n, 2))
    _, y, _ = signal.dlsim((model.A, model.B, model.C, model.D, model.dt), u)
    np.testing.assert_allclose(model.simulate(u), y, rtol=1e-8, atol=1e-9 * np.abs(y).max())
