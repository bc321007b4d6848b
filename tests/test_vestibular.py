import dataclasses
import math

import numpy as np
import pytest

from qpwash.errors import ModelError
from qpwash.vestibular import GRAVITY, VESTIBULAR_PRESETS, VestibularModel, vestibular_preset

FREQUENCIES = [0.01, 0.1, 0.5, 1.0, 3.0, 10.0, 50.0]


def eq1(m: VestibularModel, s: complex) -> complex:
    """Eq. 1 written out with the paper's T coefficients."""
    T0 = 1 / (m.tau_a * m.tau_1 * m.tau_2)
    T1 = (m.tau_a + m.tau_1 + m.tau_2) / (m.tau_a * m.tau_1 * m.tau_2)
    T2 = (m.tau_1 * m.tau_2 + m.tau_a * (m.tau_1 + m.tau_2)) / (m.tau_a * m.tau_1 * m.tau_2)
    T3 = m.G_s * m.tau_a * m.tau_L * T0
    T4 = m.G_s * m.tau_a * T0
    return (T3 * s**3 + T4 * s**2) / (s**3 + T2 * s**2 + T1 * s + T0)


def eq6(m: VestibularModel, s: complex, R: float) -> tuple[complex, complex]:
    """Eq. 6: a_hat from theta_dot and from a_x."""
    den = (s + m.B_0) * (s + m.B_1)
    from_pitch = m.G_0 * (-R * s**3 - R * m.A_0 * s**2 + GRAVITY * s + GRAVITY * m.A_0) / (s * den)
    return from_pitch, m.G_0 * (s + m.A_0) / den


@pytest.mark.parametrize("preset", sorted(VESTIBULAR_PRESETS))
@pytest.mark.parametrize("head_offset", [0.0, 0.5, 1.2])
@pytest.mark.parametrize("w", FREQUENCIES)
def test_state_space_matches_eq1_and_eq6(preset: str, head_offset: float, w: float) -> None:
    m = vestibular_preset(preset)
    A, B, C, D = m.state_space(head_offset)
    assert A.shape == (8, 8) and B.shape == (8, 2) and C.shape == (2, 8) and D.shape == (2, 2)
    s = 1j * w
    G = C @ np.linalg.solve(s * np.eye(8) - A, B) + D
    pitch, surge = eq6(m, s, head_offset)
    assert G[0, 0] == pytest.approx(eq1(m, s), rel=1e-9)
    assert abs(G[0, 1]) == 0.0
    assert G[1, 0] == pytest.approx(pitch, rel=1e-9)
    assert G[1, 1] == pytest.approx(surge, rel=1e-9)
    # The product form of Eq. 1 and the T form agree too.
    assert complex(m.scc_response(s)) == pytest.approx(eq1(m, s), rel=1e-12)


def test_presets_have_the_issue_values() -> None:
    tc = vestibular_preset("telban-cardullo")
    assert (tc.tau_a, tc.tau_1, tc.tau_2, tc.tau_L, tc.G_s) == (80, 5.73, 0.005, 0.06, 5.73)
    assert (tc.G_0, tc.A_0, tc.B_0, tc.B_1) == (50, 0.1, 0.2, 62.5)
    rn = vestibular_preset("reid-nahon")
    assert (rn.tau_a, rn.tau_1, rn.tau_2, rn.tau_L, rn.G_s) == (30, 5.3, 0.1, 0, 5.3)
    assert rn.G_0 == pytest.approx(0.4 * 13.2 / (5.33 * 0.66))
    assert (rn.A_0, rn.B_0, rn.B_1) == pytest.approx((1 / 13.2, 1 / 5.33, 1 / 0.66))
    # Otolith DC gain is K = 0.4 for both.
    for m in (tc, rn):
        assert abs(complex(m.otolith_response(0.0))) == pytest.approx(0.4)


def test_otolith_tilt_integrator_gives_g_times_theta() -> None:
    # At low frequency a_hat / theta_dot ~ K g / s: sustained tilt reads as acceleration.
    m = vestibular_preset("telban-cardullo")
    s = 1e-6j
    assert m.transfer_matrix(s)[1, 0] * s == pytest.approx(0.4 * GRAVITY, rel=1e-4)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("tau_a", 0.0, "tau_a.*> 0"),
        ("tau_2", -1.0, "tau_2.*> 0"),
        ("tau_L", -0.1, "tau_L.*>= 0"),
        ("G_0", math.inf, "G_0.*finite"),
        ("B_1", math.nan, "B_1.*finite"),
        ("G_s", "big", "G_s.*number"),
    ],
)
def test_invalid_parameters(field: str, value: object, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        dataclasses.replace(vestibular_preset("telban-cardullo"), **{field: value})


def test_unknown_preset_suggests_close_match() -> None:
    with pytest.raises(ModelError, match="did you mean 'reid-nahon'"):
        vestibular_preset("reid_nahon")
    # ModelError is also a ValueError.
    with pytest.raises(ValueError):
        vestibular_preset("nope")
