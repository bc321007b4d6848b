import numpy as np
import pytest

from qpwash.errors import RideError
from qpwash.ride import Ride, builtin_ride, random_ride, ride_from_csv


def test_doublet_pitch_samples() -> None:
    r = builtin_ride("doublet-pitch", 4.0, 0.01)
    assert r.N == 400 and r.t[-1] == pytest.approx(4.0)
    assert r.theta_dot[150] == pytest.approx(3 * np.sin(np.pi * 0.5))
    assert r.theta_dot[250] == pytest.approx(-3 * np.sin(np.pi * 0.5))
    assert r.theta_dot[50] == 0 and r.theta_dot[350] == 0
    assert np.all(r.a_x == 0)


def test_surge_ramp_and_sum() -> None:
    ramp = builtin_ride("surge-ramp", 4.0, 0.01)
    assert ramp.a_x[150] == pytest.approx(0.5) and ramp.a_x[390] == 1.0
    both = builtin_ride("pitch-surge", 4.0, 0.01)
    np.testing.assert_array_equal(both.a_x, ramp.a_x)
    np.testing.assert_array_equal(both.theta_dot, builtin_ride("doublet-pitch", 4.0, 0.01).theta_dot)


def test_random_ride_is_seeded_and_scaled() -> None:
    a = random_ride(50.0, 0.01, seed=1, theta_dot_rms=0.3, a_x_rms=0.7)
    b = random_ride(50.0, 0.01, seed=1, theta_dot_rms=0.3, a_x_rms=0.7)
    c = random_ride(50.0, 0.01, seed=2, theta_dot_rms=0.3, a_x_rms=0.7)
    np.testing.assert_array_equal(a.theta_dot, b.theta_dot)
    assert not np.allclose(a.theta_dot, c.theta_dot)
    assert np.std(a.theta_dot) == pytest.approx(0.3) and np.std(a.a_x) == pytest.approx(0.7)
    assert a.N == 5000


def test_ride_is_read_only() -> None:
    r = builtin_ride("surge-ramp", 1.0, 0.1)
    with pytest.raises(ValueError):
        r.a_x[0] = 1.0


def write(tmp_path, text: str):
    path = tmp_path / "ride.csv"
    path.write_text(text)
    return path


def test_csv_round_trip(tmp_path) -> None:
    t = np.arange(6) * 0.01
    lines = ["t,theta_dot,a_x"] + [f"{ti},{0.1 * i},{-0.2 * i}" for i, ti in enumerate(t)]
    r = ride_from_csv(write(tmp_path, "\n".join(lines) + "\n"), 0.01)
    assert r.N == 5
    np.testing.assert_allclose(r.theta_dot, 0.1 * np.arange(6))
    np.testing.assert_allclose(r.a_x, -0.2 * np.arange(6))


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,theta_dot\n0,0\n0.01,0\n0.02,0\n", "missing column 'a_x'"),
        ("t,theta_dot,a_x\n0,0,0\n0.02,0,0\n0.01,0,0\n", r"ride.csv:4: t is not increasing"),
        ("t,theta_dot,a_x\n0,0,0\n0.01,0,0\n0.03,0,0\n0.04,0,0\n", r"ride.csv:4: t is not uniform"),
        ("t,theta_dot,a_x\n0,0,0\n0.02,0,0\n0.04,0,0\n", "step of t is 0.02 s but the scenario's dt is 0.01"),
        ("t,theta_dot,a_x\n0,0,0\n0.01,nan,0\n0.02,0,0\n", r"ride.csv:3: column 'theta_dot' has a NaN"),
        ("t,theta_dot,a_x\n0,0,0\n0.01,0,inf\n0.02,0,0\n", r"ride.csv:3: column 'a_x' has a NaN or inf"),
        ("t,theta_dot,a_x\n0,0,0\n0.01,0,abc\n0.02,0,0\n", r"ride.csv:3: column 'a_x' is not a number"),
        ("t,theta_dot,a_x\n0.5,0,0\n0.51,0,0\n0.52,0,0\n", "t must start at 0"),
        ("t,theta_dot,a_x\n0,0,0\n0.01,0,0\n", "at least 3 samples"),
        ("", "malformed CSV"),
    ],
)
def test_csv_errors(tmp_path, text: str, match: str) -> None:
    with pytest.raises(RideError, match=match):
        ride_from_csv(write(tmp_path, text), 0.01)


def test_csv_missing_file(tmp_path) -> None:
    with pytest.raises(RideError, match="not found"):
        ride_from_csv(tmp_path / "nope.csv", 0.01)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": 0.0}, "dt must be finite and > 0"),
        ({"theta_dot": np.array([0, np.nan, 0])}, "non-finite sample at k = 1"),
        ({"theta_dot": np.zeros(4)}, "equal length"),
    ],
)
def test_ride_validation(kwargs, match: str) -> None:
    args = {"dt": 0.01, "theta_dot": np.zeros(3), "a_x": np.zeros(3)} | kwargs
    with pytest.raises(RideError, match=match):
        Ride(**args)


def test_duration_too_short_and_bad_random_options() -> None:
    with pytest.raises(RideError, match="too short"):
        builtin_ride("surge-ramp", 0.01, 0.01)
    with pytest.raises(RideError, match="bandwidth_hz"):
        random_ride(10.0, 0.01, bandwidth_hz=60.0)
    with pytest.raises(RideError, match="did you mean 'surge-ramp'"):
        builtin_ride("surge_ramp", 4.0, 0.01)


def test_random_attitude_ride_keeps_the_angle_bounded() -> None:
    from qpwash.ride import random_attitude_ride

    a = random_attitude_ride(400.0, 0.01, seed=4, theta_rms=0.2, a_x_rms=0.6, bandwidth_hz=0.3)
    b = random_attitude_ride(400.0, 0.01, seed=4, theta_rms=0.2, a_x_rms=0.6, bandwidth_hz=0.3)
    np.testing.assert_array_equal(a.theta_dot, b.theta_dot)
    assert a.N == 40000 and a.name == "random-attitude-4"
    # The ride's own angle dt sum_{j<k} theta_dot_j is the band-limited angle: rms 0.2, bounded.
    theta = np.concatenate([[0.0], np.cumsum(a.theta_dot) * a.dt])
    assert np.std(theta[1:]) == pytest.approx(0.2, rel=1e-9)
    assert np.max(np.abs(theta)) < 6 * 0.2
    assert np.std(a.a_x) == pytest.approx(0.6)
    # A random pitch-rate ride of the same rate drifts far further (its angle is a random walk).
    walk = (
        np.cumsum(random_ride(400.0, 0.01, seed=4, theta_dot_rms=float(np.std(a.theta_dot))).theta_dot) * 0.01
    )
    assert np.max(np.abs(walk)) > 5 * np.max(np.abs(theta))
    with pytest.raises(RideError, match="theta_rms"):
        random_attitude_ride(10.0, 0.01, theta_rms=-1.0)
    with pytest.raises(RideError, match="bandwidth_hz"):
        random_attitude_ride(10.0, 0.01, bandwidth_hz=50.0)


def test_scenario_accepts_random_attitude_and_checks_its_keys() -> None:
    from qpwash.errors import ScenarioError
    from qpwash.ride import random_attitude_ride
    from qpwash.scenario import scenario_from_dict

    base = {
        "dt": 0.02,
        "vestibular": {"preset": "reid-nahon"},
        "simulator": {"preset": "eclipse-ii"},
        "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
    }
    options = {"seed": 3, "theta_rms": 0.25, "a_x_rms": 0.4, "bandwidth_hz": 0.4}
    trajectory = {"builtin": "random-attitude", "duration": 20.0, **options}
    scenario = scenario_from_dict(base | {"trajectory": trajectory})
    expected = random_attitude_ride(20.0, 0.02, **options)
    np.testing.assert_array_equal(scenario.ride.theta_dot, expected.theta_dot)
    np.testing.assert_array_equal(scenario.ride.a_x, expected.a_x)
    with pytest.raises(ScenarioError, match="'theta_dot_rms' does not apply to builtin 'random-attitude'"):
        scenario_from_dict(base | {"trajectory": trajectory | {"theta_dot_rms": 0.3}})
    with pytest.raises(ScenarioError, match="'theta_rms' does not apply to builtin 'random'"):
        scenario_from_dict(base | {"trajectory": {"builtin": "random", "duration": 2.0, "theta_rms": 0.1}})
    with pytest.raises(ScenarioError, match="applies only to builtins"):
        scenario_from_dict(
            base | {"trajectory": {"builtin": "surge-ramp", "duration": 2.0, "theta_rms": 0.1}}
        )
