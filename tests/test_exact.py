"""The error-free transformations, the shaped step rounding and the exact running sums (issue 24, part 1).

References are exact rational numbers (:class:`fractions.Fraction`), never another floating-point
computation.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from qpwash.solvers.ipm import gen_rows

from qpwash.certificate import _scan
from qpwash.exact import shaped_step, two_prod, two_sum
from qpwash.pipeline import solve
from qpwash.ride import random_ride
from qpwash.scenario import load_scenario

FINITE = st.floats(min_value=-1e150, max_value=1e150, allow_nan=False, allow_infinity=False)


@settings(max_examples=400, deadline=None)
@given(FINITE, FINITE)
def test_two_sum_is_exact(a: float, b: float) -> None:
    s, e = two_sum(a, b)
    assert s == a + b
    assert Fraction(s) + Fraction(e) == Fraction(a) + Fraction(b)


@settings(max_examples=400, deadline=None)
@given(FINITE, FINITE)
def test_two_prod_is_exact(a: float, b: float) -> None:
    p, e = two_prod(a, b)
    assert p == a * b
    if abs(p) > 1e-290 or a == 0.0 or b == 0.0:  # exact unless the error underflows
        assert Fraction(p) + Fraction(e) == Fraction(a) * Fraction(b)


def _errors(u: np.ndarray, du: np.ndarray, alpha: float, out: np.ndarray, j: int) -> list[Fraction]:
    """Exact ``out_k - (u_k + alpha du_k)`` of column ``j``."""
    fa = Fraction(alpha)
    return [
        Fraction(o) - (Fraction(x) + fa * Fraction(d))
        for o, x, d in zip(out[:, j], u[:, j], du[:, j], strict=True)
    ]


def _running(errors: list[Fraction]) -> tuple[Fraction, Fraction]:
    """The largest ``|sum_{j<=k} e_j|`` and ``|sum_{i<=k} sum_{j<=i} e_j|`` over ``k``."""
    first = second = Fraction(0)
    worst1 = worst2 = Fraction(0)
    for e in errors:
        first += e
        second += first
        worst1, worst2 = max(worst1, abs(first)), max(worst2, abs(second))
    return worst1, worst2


@settings(max_examples=15, deadline=None)
@given(st.integers(min_value=0, max_value=2**31), st.floats(min_value=1e-3, max_value=1.0))
def test_shaped_step_keeps_the_running_sums_of_the_exact_step(seed: int, alpha: float) -> None:
    # A step late in a run: a direction much smaller than the iterate, which plain rounding
    # loses half a spacing of at every sample.
    rng = np.random.default_rng(seed)
    n = 2000
    u = rng.uniform(-2.0, 2.0, (n, 2))
    du = rng.standard_normal((n, 2)) * 1e-9
    out = np.empty_like(u)
    shaped_step(u, du, alpha, np.full(2, np.inf), out)
    ulp = Fraction(float(np.spacing(2.0)))
    for j in range(2):
        errors = _errors(u, du, alpha, out, j)
        assert max(abs(e) for e in errors) <= 2 * ulp  # each sample within 2 spacings of the exact step
        first, second = _running(errors)
        assert first <= ulp and second <= ulp / 2
    # The check can fail: plain rounding's double sum walks away (about N^1.5 / sqrt 3 / 4 spacings).
    plain = u + alpha * du
    _, second_plain = _running(_errors(u, du, alpha, plain, 0))
    assert second_plain > 100 * ulp


def test_shaped_step_keeps_inputs_strictly_inside_their_limits() -> None:
    rng = np.random.default_rng(7)
    n = 500
    lim = 1.5
    inner = float(np.nextafter(lim, 0.0))
    u = np.full((n, 2), inner)
    u[::2] *= -1.0
    du = rng.standard_normal((n, 2)) * 1e-15
    out = np.empty_like(u)
    shaped_step(u, du, 1.0, np.array([inner, np.inf]), out)
    assert np.all(np.abs(out[:, 0]) <= inner)
    assert np.any(np.abs(out[:, 1]) > inner)  # the column without a limit is not clipped


def _exact_kinematics(u: np.ndarray, dt: float) -> list[tuple[Fraction, Fraction, Fraction]]:
    """Exact ``(theta, v, d)`` at each sample (before its input acts), from rest."""
    fdt = Fraction(dt)
    th = v = d = Fraction(0)
    out = []
    for a0, a1 in u:
        out.append((th, v, d))
        d += fdt * v + fdt * fdt * Fraction(a1) / 2
        th += fdt * Fraction(a0)
        v += fdt * Fraction(a1)
    return out


def _neumaier(s: float, c: float, x: float) -> tuple[float, float]:
    t = s + x
    c += (s - t) + x if abs(s) >= abs(x) else (x - t) + s
    return t, c


def test_row_values_and_certificate_slacks_are_exact_to_their_last_rounding() -> None:
    # The sums hold d = dt^2 (sum V + a/2) with no product, so each value is within two
    # spacings of the exact one; Neumaier sums of dt v + dt^2 a / 2 were 48 spacings off at this
    # N (growing as N^1.5).
    rng = np.random.default_rng(11)
    n, dt = 20000, 0.01
    w = rng.standard_normal((n + 1, 2)) * np.array([0.3, 2.0])
    u = np.diff(w, axis=0)  # large inputs, small states: the rounding of dt a shows
    exact = _exact_kinematics(u, dt)
    kern = gen_rows.kernels(gen_rows.RowPattern(n_pairs=1))
    span = np.array([[0, 5]], dtype=np.int64)
    cols = np.array([[q, int(q >= 2), q - 2, q - 2] for q in range(5)], dtype=np.int64)
    y = np.empty((n, 5))
    kern.values(u, dt, np.zeros((1, 3)), span, cols, np.zeros((1, 0, 6)), y)
    for i in range(3):
        true = np.array([float(e[i]) for e in exact])
        err = max(abs(Fraction(a) - e[i]) for a, e in zip(y[:, 2 + i], exact, strict=True))
        assert err <= 2 * Fraction(float(np.max(np.spacing(np.abs(true))))), (i, float(err))
    # The check can fail: Neumaier sums of the products dt v + dt^2 a / 2 (the sums before).
    d = c = v = cv = 0.0
    worst = Fraction(0)
    for (_, a1), e in zip(u, exact, strict=True):
        worst = max(worst, abs(Fraction(d + c) - e[2]))
        d, c = _neumaier(d, c, dt * (v + cv) + 0.5 * dt * dt * a1)
        v, cv = _neumaier(v, cv, dt * a1)
    spacing_d = Fraction(float(np.max(np.spacing(np.abs([float(e[2]) for e in exact])))))
    assert worst > 20 * spacing_d  # 48 spacings; the rows' sums: 0.93 (measured)
    # The certificate's complementarity of one multiplier on d at every sample: sum (lim - d_k).
    lim = np.array([np.inf, np.inf, np.inf, np.inf, 50.0])
    lam = np.zeros((n, 5))
    lam[:, 4] = 1.0
    _, compl = _scan(u, lam, True, dt, np.zeros(3), lim, False)
    exact_compl = sum(Fraction(50.0) - e[2] for e in exact)
    assert abs(Fraction(compl) - exact_compl) <= n * 4 * Fraction(float(np.spacing(50.0)))


@pytest.mark.slow
def test_high_accuracy_at_n_1e5_is_optimal_without_the_rounding_floor() -> None:
    # Before (plain rounding of the step and dt a products in the sums) this ride stopped at
    # the rounding floor ("s'z ... stopped at the rounding floor"); now s'z <= 1e-9 itself.
    base = load_scenario(
        Path(__file__).resolve().parents[1] / "experiments" / "scenarios" / "random-ride.toml"
    )
    ride = random_ride(100_000 * base.dt, base.dt, seed=0)
    outcome = solve(base.with_ride(ride), "fftcg", "operator", "high")
    assert outcome.status == "optimal", outcome.message
    assert "rounding floor" not in outcome.message
    cert = outcome.certificate
    assert cert is not None and cert.passes(1e-9), cert
    assert cert.gap_rel <= 1e-11 and cert.excess_rel == 0.0
