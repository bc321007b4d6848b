import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from qpwash.errors import ModelError
from qpwash.simulator import SIMULATOR_PRESETS, SimulatorLimits, platform_states
from qpwash.simulator6 import (
    LIMIT6_NAMES,
    LIMITS6_PRESETS,
    STATE6_NAMES,
    Limits6,
    limits6_preset,
    platform_quantities6,
    platform_states6,
)
from qpwash.vestibular import GRAVITY, VESTIBULAR_PRESETS, VestibularModel
from qpwash.vestibular6 import (
    INPUTS,
    PLANE_CHANNELS,
    PLANES,
    SENSED,
    VESTIBULAR6_PRESETS,
    CanalParams,
    OtolithParams,
    Vestibular6,
    layout,
    vestibular6_preset,
)

FREQUENCIES = [0.01, 0.1, 0.5, 1.0, 3.0, 10.0, 50.0]
HEAD_OFFSETS = [0.0, 0.5, 1.2]
S = np.diag([-1.0, 1.0])


def ss_transfer(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: complex) -> np.ndarray:
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


def assert_entrywise(G: np.ndarray, T: np.ndarray, rel: float) -> None:
    """|G - T| <= rel |T| entry by entry: structural zeros must be exact zeros."""
    assert G.shape == T.shape
    bad = np.abs(G - T) > rel * np.abs(T)
    assert not bad.any(), f"entries {np.argwhere(bad).tolist()} differ: {G[bad]} vs {T[bad]}"


def mixed_model() -> Vestibular6:
    """Different parameters on every axis, so a mixed-up axis shows."""
    rn = vestibular6_preset("reid-nahon")
    tc = vestibular6_preset("telban-cardullo")
    return dataclasses.replace(rn, yaw=tc.yaw, y=OtolithParams(G_0=30.0, A_0=0.2, B_0=0.3, B_1=40.0), z=tc.z)


MODELS = {**VESTIBULAR6_PRESETS, "mixed": mixed_model()}


# ---------------------------------------------------------------- state space vs Eq. 1, 3
@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("head_offset", HEAD_OFFSETS)
@pytest.mark.parametrize("plane", PLANES)
def test_plane_state_space_matches_transfer_functions(name: str, head_offset: float, plane: str) -> None:
    m = MODELS[name]
    A, B, C, D = m.plane_state_space(plane, head_offset)
    k = len(PLANE_CHANNELS[plane])
    n = {"pitch-surge": 8, "roll-sway": 8, "yaw": 3, "heave": 2}[plane]
    assert A.shape == (n, n) and B.shape == (n, k) and C.shape == (k, n) and D.shape == (k, k)
    ch = PLANE_CHANNELS[plane]
    for w in FREQUENCIES:
        s = 1j * w
        assert_entrywise(ss_transfer(A, B, C, D, s), m.transfer_matrix(s, head_offset)[np.ix_(ch, ch)], 1e-10)


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("head_offset", HEAD_OFFSETS)
def test_full_state_space_matches_transfer_matrix(name: str, head_offset: float) -> None:
    m = MODELS[name]
    A, B, C, D = m.state_space(head_offset)
    assert A.shape == (21, 21) and B.shape == (21, 6) and C.shape == (6, 21) and D.shape == (6, 6)
    for w in FREQUENCIES:
        assert_entrywise(ss_transfer(A, B, C, D, 1j * w), m.transfer_matrix(1j * w, head_offset), 1e-10)


def test_transfer_matrix_signs_follow_the_specific_forces() -> None:
    # Sustained pitch-up reads as forward force +K g theta; roll right as -K g phi in sway.
    m = vestibular6_preset("telban-cardullo")
    s = 1e-6j
    G = m.transfer_matrix(s)
    assert G[3, 1] * s == pytest.approx(0.4 * GRAVITY, rel=1e-4)
    assert G[4, 0] * s == pytest.approx(-0.4 * GRAVITY, rel=1e-4)
    # Head offset: at high frequency -R s theta_dot in f_x, +R s phi_dot in f_y (both times O(s)).
    R, s = 1.0, 1e3j
    G0 = m.transfer_matrix(s, 0.0)
    GR = m.transfer_matrix(s, R)
    assert (GR[3, 1] - G0[3, 1]) == pytest.approx(-R * s * G0[3, 3], rel=1e-12)
    assert (GR[4, 0] - G0[4, 0]) == pytest.approx(R * s * G0[4, 4], rel=1e-12)


# ---------------------------------------------------------------- the 2-DOF path is untouched
@pytest.mark.parametrize("name", sorted(VESTIBULAR_PRESETS))
@pytest.mark.parametrize("head_offset", HEAD_OFFSETS)
def test_pitch_surge_plane_is_the_2dof_model_exactly(name: str, head_offset: float) -> None:
    two = VESTIBULAR_PRESETS[name].state_space(head_offset)
    for six in (vestibular6_preset(name), Vestibular6.from_2dof(VESTIBULAR_PRESETS[name])):
        for a, b in zip(six.plane_state_space("pitch-surge", head_offset), two, strict=True):
            assert np.array_equal(a, b)
        # ... and inside the full model too, in the first 8 states.
        A, B, C, D = six.state_space(head_offset)
        assert np.array_equal(A[:8, :8], two[0])
        assert np.array_equal(B[:8][:, [1, 3]], two[1])
        assert np.array_equal(C[[1, 3]][:, :8], two[2])
        assert np.array_equal(D[np.ix_([1, 3], [1, 3])], two[3])


# ---------------------------------------------------------------- roll-sway mirror
@pytest.mark.parametrize("head_offset", HEAD_OFFSETS)
def test_roll_sway_is_the_mirrored_realisation(head_offset: float) -> None:
    m = mixed_model()
    A, B, C, D = m.plane_model("roll-sway").state_space(head_offset)
    Ar, Br, Cr, Dr = m.plane_state_space("roll-sway", head_offset)
    assert np.array_equal(Ar, A)
    assert np.array_equal(Br, B @ S)
    assert np.array_equal(Cr, S @ C)
    assert np.array_equal(Dr, S @ D @ S)


def zoh_simulate(ss: tuple[np.ndarray, ...], u: np.ndarray, dt: float) -> np.ndarray:
    """ZOH discretisation (as qpwash.discretize) and a plain state recursion from rest."""
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete(ss, dt, method="zoh")
    x = np.zeros(Ad.shape[0])
    y = np.empty((len(u), Cd.shape[0]))
    for k, uk in enumerate(u):
        y[k] = Cd @ x + Dd @ uk
        x = Ad @ x + Bd @ uk
    return y


def mirror_error(m: Vestibular6, head_offset: float, dt: float, seed: int) -> float:
    """max |roll-sway outputs - S (pitch-surge outputs of S u)| / max |outputs|."""
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(size=(3000, 2)), axis=0) * [0.01, 0.05]  # (phi_dot, a_y)
    y_rs = zoh_simulate(m.plane_state_space("roll-sway", head_offset), u, dt)
    y_ps = zoh_simulate(m.plane_state_space("pitch-surge", head_offset), u @ S, dt)
    return float(np.max(np.abs(y_rs - y_ps @ S)) / np.max(np.abs(y_rs)))


@pytest.mark.parametrize("name", sorted(VESTIBULAR6_PRESETS))
@pytest.mark.parametrize("head_offset, dt, seed", [(0.0, 0.01, 1), (0.8, 0.01, 2), (1.2, 0.002, 3)])
def test_mirror_property_on_a_random_ride(name: str, head_offset: float, dt: float, seed: int) -> None:
    base = vestibular6_preset(name)
    m = dataclasses.replace(base, roll=base.pitch, y=base.x)  # roll plane = pitch plane parameters
    assert mirror_error(m, head_offset, dt, seed) <= 1e-12  # measured: 0.0 (bit for bit)
    # The test can fail: with the Reid-Nahon roll canal (6.1 s, not 5.3 s) p_hat differs.
    if name == "reid-nahon":
        assert mirror_error(base, head_offset, dt, seed) > 1e-6


# ---------------------------------------------------------------- block diagonal, restriction
def stacked_planes(m: Vestibular6, head_offset: float) -> tuple[np.ndarray, ...]:
    blocks = [m.plane_state_space(p, head_offset) for p in PLANES]
    n = sum(b[0].shape[0] for b in blocks)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, 6)), np.zeros((6, n)), np.zeros((6, 6))
    start = 0
    for plane, (Ap, Bp, Cp, Dp) in zip(PLANES, blocks, strict=True):
        ch = list(PLANE_CHANNELS[plane])
        sl = slice(start, start + Ap.shape[0])
        A[sl, sl], B[sl, ch], C[ch, sl] = Ap, Bp, Cp
        D[np.ix_(ch, ch)] = Dp
        start = sl.stop
    return A, B, C, D


@pytest.mark.parametrize("head_offset", HEAD_OFFSETS)
def test_full_model_is_the_planes_stacked(head_offset: float) -> None:
    m = mixed_model()
    for got, want in zip(m.state_space(head_offset), stacked_planes(m, head_offset), strict=True):
        assert np.array_equal(got, want)
    outputs, states = layout()
    assert outputs == SENSED and len(states) == 21
    assert states[0] == "pitch-surge:canal:0" and states[8] == "roll-sway:canal:0"
    assert states[16:19] == ("yaw:canal:0", "yaw:canal:1", "yaw:canal:2")
    assert states[19:] == ("heave:otolith:0", "heave:otolith:1")


ACTIVE_CASES = [
    (("theta_dot", "a_x"), ("q_hat", "f_x_hat"), 8),
    (("theta_dot",), ("q_hat", "f_x_hat"), 6),
    (("a_x",), ("f_x_hat",), 2),
    (("phi_dot",), ("p_hat", "f_y_hat"), 6),
    (("phi_dot", "a_y"), ("p_hat", "f_y_hat"), 8),
    (("psi_dot", "a_z"), ("r_hat", "f_z_hat"), 5),
    (("phi_dot", "a_x", "a_z"), ("p_hat", "f_x_hat", "f_y_hat", "f_z_hat"), 10),
    (("a_x", "a_y", "a_z"), ("f_x_hat", "f_y_hat", "f_z_hat"), 6),
    (INPUTS, SENSED, 21),
]


@pytest.mark.parametrize("active, outputs, n", ACTIVE_CASES)
def test_active_channel_restriction(active: tuple[str, ...], outputs: tuple[str, ...], n: int) -> None:
    m = mixed_model()
    R = 0.7
    A, B, C, D = m.state_space(R, active)
    got_outputs, states = layout(active)
    assert got_outputs == outputs and len(states) == n
    assert A.shape == (n, n) and B.shape == (n, len(active)) and C.shape == (len(outputs), n)
    rows = [SENSED.index(o) for o in outputs]
    cols = [INPUTS.index(a) for a in active]
    # The restriction is the full model's submatrix on the kept states, rows and columns ...
    Af, Bf, Cf, Df = m.state_space(R)
    keep = [layout()[1].index(label) for label in states]
    assert np.array_equal(A, Af[np.ix_(keep, keep)])
    assert np.array_equal(B, Bf[np.ix_(keep, cols)])
    assert np.array_equal(C, Cf[np.ix_(rows, keep)])
    assert np.array_equal(D, Df[np.ix_(rows, cols)])
    # ... with the same transfer matrix (the dropped states are not driven).
    for w in FREQUENCIES:
        assert_entrywise(
            ss_transfer(A, B, C, D, 1j * w), m.transfer_matrix(1j * w, R)[np.ix_(rows, cols)], 1e-10
        )


@pytest.mark.parametrize(
    "active, match",
    [
        ((), "at least one input"),
        (("theta_dot", "roll"), "unknown input 'roll'"),
        (("a_x", "theta_dot"), "INPUTS order"),
        (("a_x", "a_x"), "distinct"),
        ("a_x", "sequence of input names"),
    ],
)
def test_invalid_active(active: object, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        mixed_model().state_space(0.0, active)  # type: ignore[arg-type]
    with pytest.raises(ModelError, match=match):
        layout(active)  # type: ignore[arg-type]


# ---------------------------------------------------------------- presets and validation
def test_presets_per_axis_values() -> None:
    rn = vestibular6_preset("reid-nahon")
    for axis, tau in (("roll", 6.1), ("pitch", 5.3), ("yaw", 10.2)):
        c = getattr(rn, axis)
        assert (c.tau_a, c.tau_1, c.tau_2, c.tau_L, c.G_s) == (30.0, tau, 0.1, 0.0, tau)
    for axis in ("x", "y", "z"):
        o = getattr(rn, axis)
        assert o.G_0 == pytest.approx(0.4 * 13.2 / (5.33 * 0.66))
        assert (o.A_0, o.B_0, o.B_1) == pytest.approx((1 / 13.2, 1 / 5.33, 1 / 0.66))
        assert abs(o.response(0.0)) == pytest.approx(0.4)
    tc = vestibular6_preset("telban-cardullo")
    for axis in ("roll", "pitch", "yaw"):
        c = getattr(tc, axis)
        assert (c.tau_a, c.tau_1, c.tau_2, c.tau_L, c.G_s) == (80.0, 5.73, 0.005, 0.06, 5.73)
    for axis in ("x", "y", "z"):
        o = getattr(tc, axis)
        assert (o.G_0, o.A_0, o.B_0, o.B_1) == (50.0, 0.1, 0.2, 62.5)


def test_from_2dof_sets_every_axis() -> None:
    two = VestibularModel(tau_a=40, tau_1=6, tau_2=0.02, tau_L=0.1, G_s=5, G_0=20, A_0=0.3, B_0=0.4, B_1=30)
    six = Vestibular6.from_2dof(two)
    canal = CanalParams(tau_a=40, tau_1=6, tau_2=0.02, tau_L=0.1, G_s=5)
    otolith = OtolithParams(G_0=20, A_0=0.3, B_0=0.4, B_1=30)
    assert six == Vestibular6.uniform(canal, otolith)
    assert six.as_dict()["yaw"] == dataclasses.asdict(canal)
    with pytest.raises(ModelError, match="from_2dof needs a VestibularModel, got dict"):
        Vestibular6.from_2dof({})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "cls, field, value, match",
    [
        (CanalParams, "tau_a", 0.0, "canal parameter 'tau_a' must be > 0"),
        (CanalParams, "tau_2", -1.0, "canal parameter 'tau_2' must be > 0"),
        (CanalParams, "tau_L", -0.1, "canal parameter 'tau_L' must be >= 0"),
        (CanalParams, "G_s", math.inf, "canal parameter 'G_s' must be finite"),
        (CanalParams, "tau_1", "5", "canal parameter 'tau_1' must be a number"),
        (OtolithParams, "B_1", math.nan, "otolith parameter 'B_1' must be finite"),
        (OtolithParams, "A_0", 0.0, "otolith parameter 'A_0' must be > 0"),
        (OtolithParams, "G_0", True, "otolith parameter 'G_0' must be a number"),
    ],
)
def test_invalid_axis_parameters(cls: type, field: str, value: object, match: str) -> None:
    base = vestibular6_preset("telban-cardullo")
    params = base.pitch if cls is CanalParams else base.x
    with pytest.raises(ModelError, match=match):
        dataclasses.replace(params, **{field: value})


def test_invalid_vestibular6_and_names() -> None:
    tc = vestibular6_preset("telban-cardullo")
    with pytest.raises(ModelError, match="field 'yaw' must be CanalParams, got OtolithParams"):
        dataclasses.replace(tc, yaw=tc.x)
    with pytest.raises(ModelError, match="field 'z' must be OtolithParams, got float"):
        dataclasses.replace(tc, z=1.0)
    with pytest.raises(ModelError, match=r"unknown plane 'roll'.*did you mean 'roll-sway'"):
        tc.plane_state_space("roll")
    with pytest.raises(ModelError, match="needs s != 0"):
        tc.transfer_matrix(0.0)
    with pytest.raises(ModelError, match="head_offset must be finite"):
        tc.plane_state_space("pitch-surge", math.nan)
    with pytest.raises(ModelError, match="did you mean 'reid-nahon'"):
        vestibular6_preset("reid_nahon")


# ---------------------------------------------------------------- kinematics
def naive_states(u: np.ndarray, dt: float) -> np.ndarray:
    """The recursions written out, one sample at a time, plain sums."""
    angle, v, d = np.zeros(3), np.zeros(3), np.zeros(3)
    out = np.empty((len(u), 9))
    for k, uk in enumerate(u):
        out[k] = np.concatenate([angle, v, d])
        rates, acc = uk[:3], uk[3:]
        d = d + v * dt + 0.5 * acc * dt * dt
        v = v + acc * dt
        angle = angle + rates * dt
    return out


def test_kinematics_against_the_naive_recursion() -> None:
    rng = np.random.default_rng(7)
    u = rng.normal(size=(2001, 6)) * [0.5, 0.4, 0.3, 1.0, 0.8, 0.6] + [0.1, -0.2, 0.0, 0.3, -0.1, 0.05]
    dt = 0.01
    got = platform_states6(u, dt)
    want = naive_states(u, dt)
    assert got.shape == (2001, 9) and len(STATE6_NAMES) == 9
    scale = np.max(np.abs(want), axis=0)
    assert np.all(np.max(np.abs(got - want), axis=0) <= 1e-12 * scale)
    # Each axis is the 2-DOF kinematics bit for bit.
    for rate, acc, cols in ((0, 4, (0, 4, 7)), (1, 3, (1, 3, 6)), (2, 5, (2, 5, 8))):
        for col, two in zip(cols, platform_states(u[:, [rate, acc]], dt), strict=True):
            assert np.array_equal(got[:, col], two)
    q = platform_quantities6(u, dt)
    assert q.shape == (2001, 15) and len(LIMIT6_NAMES) == 15
    assert np.array_equal(q[:, :6], u) and np.array_equal(q[:, 6:], got)


@pytest.mark.parametrize(
    "u, dt, match",
    [
        (np.zeros((5, 2)), 0.01, r"shape \(N\+1, 6\), got \(5, 2\)"),
        (np.zeros(6), 0.01, r"shape \(N\+1, 6\), got \(6,\)"),
        (np.zeros((5, 6)), 0.0, "dt must be finite and > 0"),
        (np.zeros((5, 6)), math.inf, "dt must be finite and > 0"),
    ],
)
def test_kinematics_invalid_input(u: np.ndarray, dt: float, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        platform_states6(u, dt)


# ---------------------------------------------------------------- Limits6
def test_limits6_from_2dof_and_aliases() -> None:
    two = SimulatorLimits(theta_dot_max=1.5, a_max=2.0, theta_max=0.3, v_max=0.5, d_max=0.2, head_offset=0.9)
    six = Limits6.from_2dof(two, z_max=0.1, psi_max=math.inf)
    assert (six.phi_dot_max, six.theta_dot_max, six.psi_dot_max) == (1.5, 1.5, 1.5)
    assert (six.a_x_max, six.a_y_max, six.a_z_max) == (2.0, 2.0, 2.0)
    assert (six.phi_max, six.theta_max, six.psi_max) == (0.3, 0.3, math.inf)
    assert (six.v_x_max, six.v_y_max, six.v_z_max) == (0.5, 0.5, 0.5)
    assert (six.x_max, six.y_max, six.z_max) == (0.2, 0.2, 0.1)
    assert (six.a_max, six.v_max, six.d_max, six.head_offset) == (2.0, 0.5, 0.2, 0.9)
    assert six.plane_limits("pitch-surge") == two
    assert Limits6.from_2dof(two, y_max=0.05).plane_limits("roll-sway") == dataclasses.replace(
        two, d_max=0.05
    )
    assert six.limit_vector().tolist() == [six.limit(n) for n in LIMIT6_NAMES]
    assert six.limit("z") == 0.1


def test_limits6_eclipse_ii_preset() -> None:
    e = limits6_preset("eclipse-ii")
    assert e.plane_limits("pitch-surge") == SIMULATOR_PRESETS["eclipse-ii"]
    assert (e.x_max, e.y_max, e.z_max) == (0.0372, 0.0372, 0.0393)
    assert {e.limit(n) for n in LIMIT6_NAMES[:3]} == {2.0}
    assert {e.limit(n) for n in ("a_x", "a_y", "a_z")} == {0.98}
    assert {e.limit(n) for n in ("v_x", "v_y", "v_z")} == {0.2}
    assert {e.limit(n) for n in ("phi", "theta", "psi")} == {math.inf}
    assert set(LIMITS6_PRESETS) == {"eclipse-ii"}


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("phi_dot_max", 0.0, "limit 'phi_dot_max' must be > 0"),
        ("a_z_max", -1.0, "limit 'a_z_max' must be > 0"),
        ("y_max", -math.inf, "limit 'y_max' must be > 0"),
        ("psi_max", math.nan, "field 'psi_max' must not be NaN"),
        ("v_y_max", "0.2", "field 'v_y_max' must be a number"),
        ("z_max", False, "field 'z_max' must be a number"),
        ("head_offset", math.inf, "field 'head_offset' must be finite"),
    ],
)
def test_limits6_invalid(field: str, value: object, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        dataclasses.replace(limits6_preset("eclipse-ii"), **{field: value})


def test_limits6_invalid_names() -> None:
    e = limits6_preset("eclipse-ii")
    with pytest.raises(ModelError, match=r"unknown Limits6 field 'zmax'.*did you mean 'z_max'"):
        Limits6.from_2dof(SIMULATOR_PRESETS["eclipse-ii"], zmax=0.1)
    with pytest.raises(ModelError, match="from_2dof needs a SimulatorLimits, got Limits6"):
        Limits6.from_2dof(e)  # type: ignore[arg-type]
    with pytest.raises(ModelError, match=r"two-input plane.*choices: pitch-surge, roll-sway"):
        e.plane_limits("yaw")
    with pytest.raises(ModelError, match="unknown limited quantity 'd'"):
        e.limit("d")
    with pytest.raises(ModelError, match="did you mean 'eclipse-ii'"):
        limits6_preset("eclipse")
