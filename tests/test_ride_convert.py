"""JSBSim rides without JSBSim: the specific-force conversion, the resampling, the CSV, the CLI errors."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpwash.cli import main
from qpwash.errors import RideError
from qpwash.jsbsim_ride import (
    COLUMNS,
    INSTALL_HINT,
    JSBSimMissing,
    kinematic_acceleration,
    require_jsbsim,
    resample,
    resolve_script,
)
from qpwash.ride import ride_from_csv
from qpwash.ride_cli import write_ride_csv
from qpwash.scenario import load_scenario

G = 9.81


def body_from_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix taking NED vectors into body axes (aerospace ZYX Euler angles), built from its factors."""

    def rx(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])

    def ry(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])

    return rx(phi) @ ry(theta) @ rz(psi)


# ----------------------------------------------------------------- conversion
def test_level_flight_and_rest_give_zero() -> None:
    a = kinematic_acceleration(0.0, 0.0, -G, 0.0, 0.0, G)
    np.testing.assert_allclose(a, 0.0, atol=1e-15)


@pytest.mark.parametrize(("phi", "theta"), [(0.0, 0.3), (0.4, 0.0), (-0.7, 0.2), (0.3, -0.5), (2.0, 1.2)])
def test_unaccelerated_at_any_attitude_gives_zero(phi: float, theta: float) -> None:
    # At rest on a slope, or in steady flight, the specific force cancels gravity: f = -g_b.
    g_b = body_from_ned(phi, theta, 0.9) @ np.array([0.0, 0.0, G])
    a = kinematic_acceleration(*(-g_b), phi, theta, G)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)


def test_take_off_roll_gives_positive_surge() -> None:
    a_x, a_y, a_z = kinematic_acceleration(2.0, 0.0, -G, 0.0, 0.0, G)
    assert a_x == pytest.approx(2.0) and a_y == 0.0 and a_z == pytest.approx(0.0)


def test_nose_up_at_rest_reads_forward_specific_force_but_no_acceleration() -> None:
    theta = 0.2  # parked nose-up: an accelerometer reads +g sin(theta) forward
    a_x, _, _ = kinematic_acceleration(G * math.sin(theta), 0.0, -G * math.cos(theta), 0.0, theta, G)
    assert a_x == pytest.approx(0.0, abs=1e-12)


def test_coordinated_turn_is_horizontal_centripetal() -> None:
    phi = math.radians(60.0)
    n = 1.0 / math.cos(phi)  # load factor 2: f = (0, 0, -n g)
    a = np.array(kinematic_acceleration(0.0, 0.0, -n * G, phi, 0.0, G))
    assert a[1] == pytest.approx(G * math.sin(phi))
    assert a[2] == pytest.approx(G * math.cos(phi) - n * G)  # a_z < 0: more than 1 g felt
    ned = body_from_ned(phi, 0.0, 0.0).T @ a
    assert ned[2] == pytest.approx(0.0, abs=1e-12)  # no vertical acceleration
    assert math.hypot(ned[0], ned[1]) == pytest.approx(G * math.tan(phi))


def test_pull_up_and_push_over_signs() -> None:
    assert kinematic_acceleration(0.0, 0.0, -1.5 * G, 0.0, 0.0, G)[2] == pytest.approx(-0.5 * G)
    assert kinematic_acceleration(0.0, 0.0, -0.5 * G, 0.0, 0.0, G)[2] == pytest.approx(0.5 * G)


@settings(max_examples=60, deadline=None)
@given(
    f=st.tuples(*(st.floats(-30, 30) for _ in range(3))),
    phi=st.floats(-math.pi, math.pi),
    theta=st.floats(-1.5, 1.5),
    psi=st.floats(-math.pi, math.pi),
    g=st.floats(9.7, 9.9),
)
def test_acceleration_is_specific_force_plus_gravity_in_body_axes(f, phi, theta, psi, g) -> None:
    a = np.array(kinematic_acceleration(*f, phi, theta, g))
    g_b = body_from_ned(phi, theta, psi) @ np.array([0.0, 0.0, g])
    np.testing.assert_allclose(a, np.array(f) + g_b, atol=1e-12)


def test_small_angles_match_the_washout_tilt_terms() -> None:
    # qpwash's model: f_x = a_x + g theta, f_y = a_y - g phi, to first order.
    phi, theta = 1e-4, -2e-4
    f = (0.3, -0.2, -G + 0.1)
    a_x, a_y, a_z = kinematic_acceleration(*f, phi, theta, G)
    assert f[0] - a_x == pytest.approx(G * theta, rel=1e-7)
    assert f[1] - a_y == pytest.approx(-G * phi, rel=1e-7)
    assert a_z == pytest.approx(f[2] + G, abs=1e-6)


def test_conversion_broadcasts_arrays() -> None:
    theta = np.linspace(-0.3, 0.3, 7)
    a_x, a_y, a_z = kinematic_acceleration(G * np.sin(theta), 0.0, -G * np.cos(theta), 0.0, theta, G)
    assert a_x.shape == a_y.shape == a_z.shape == (7,)
    np.testing.assert_allclose([a_x, a_y, a_z], 0.0, atol=1e-12)


# ----------------------------------------------------------------- resampling
def test_resample_is_exact_on_linear_channels() -> None:
    t = np.arange(0.0, 2.0 + 1e-12, 1.0 / 120.0)
    t_out, out = resample(t, {"x": 3.0 * t - 1.0, "y": np.ones_like(t)}, 0.01)
    assert t_out[0] == 0.0 and len(t_out) == 201
    np.testing.assert_allclose(np.diff(t_out), 0.01, rtol=1e-12)
    np.testing.assert_allclose(out["x"], 3.0 * t_out - 1.0, atol=1e-12)
    np.testing.assert_allclose(out["y"], 1.0)


def test_resample_start_and_duration() -> None:
    t = np.linspace(0.0, 10.0, 1201)
    t_out, out = resample(t, {"x": t**2}, 0.1, 2.0, start=3.0)
    np.testing.assert_allclose(t_out, np.arange(21) * 0.1, atol=1e-12)
    np.testing.assert_allclose(out["x"], (3.0 + t_out) ** 2, rtol=1e-3)
    assert out["x"][0] == pytest.approx(9.0)


def test_resample_stops_on_the_last_whole_step_and_never_extrapolates() -> None:
    t = np.array([0.0, 0.5, 1.0, 1.005])
    t_out, out = resample(t, {"x": np.array([0.0, 1.0, 2.0, 100.0])}, 0.3)
    np.testing.assert_allclose(t_out, [0.0, 0.3, 0.6, 0.9], atol=1e-12)
    assert np.all(out["x"] <= 2.0)


@pytest.mark.parametrize(
    ("t", "kwargs", "match"),
    [
        ([0.0, 0.1, 0.1, 0.3], {}, "not strictly increasing"),
        ([0.0, 0.2, 0.1], {}, "not strictly increasing"),
        ([0.0], {}, "at least 2 source samples"),
        ([0.0, 0.1, 0.2], {"dt": 0.0}, "dt must be finite and > 0"),
        ([0.0, 0.1, 0.2], {"dt": math.nan}, "dt must be finite and > 0"),
        ([0.0, 0.1, 0.2], {"duration": 1.0}, "longer than the recorded run"),
        ([0.0, 0.1, 0.2], {"duration": -1.0}, "duration must be finite and > 0"),
        ([0.0, 0.1, 0.2], {"dt": 0.1, "duration": 0.15}, "need N >= 2"),
        ([0.0, 0.1, 0.2], {"start": 0.5}, "start must be in"),
        ([0.0, 0.1, 0.2], {"start": -0.1}, "start must be in"),
    ],
)
def test_resample_rejects(t, kwargs, match) -> None:
    args = {"dt": 0.01, **kwargs}
    with pytest.raises(RideError, match=match):
        resample(np.array(t), {"x": np.zeros(len(t))}, args.pop("dt"), args.pop("duration", None), **args)


def test_resample_rejects_channel_of_other_length() -> None:
    with pytest.raises(RideError, match="channel 'x' has shape"):
        resample(np.array([0.0, 0.1, 0.2]), {"x": np.zeros(2)}, 0.01)


# ----------------------------------------------------------------- CSV
def _frame(n: int = 5, dt: float = 0.01) -> pd.DataFrame:
    t = np.arange(n) * dt
    return pd.DataFrame({c: (t if c == "t" else np.sin(t * (i + 1))) for i, c in enumerate(COLUMNS)})


def test_csv_header_and_the_2dof_reader(tmp_path) -> None:
    path = tmp_path / "ride.csv"
    frame = _frame()
    write_ride_csv(frame, path)
    assert path.read_text().splitlines()[0] == "t,phi_dot,theta_dot,psi_dot,a_x,a_y,a_z"
    assert COLUMNS == ("t", "phi_dot", "theta_dot", "psi_dot", "a_x", "a_y", "a_z")
    ride = ride_from_csv(path, 0.01)  # the pitch-surge reader ignores the other columns
    assert ride.N == 4
    np.testing.assert_allclose(ride.theta_dot, frame["theta_dot"], rtol=1e-8)
    np.testing.assert_allclose(ride.a_x, frame["a_x"], rtol=1e-8)
    assert [p.name for p in tmp_path.iterdir()] == ["ride.csv"]  # no temporary file left


def test_csv_needs_every_column(tmp_path) -> None:
    with pytest.raises(RideError, match="lacks the columns a_z"):
        write_ride_csv(_frame().drop(columns="a_z"), tmp_path / "x.csv")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------- script names
def test_resolve_script_in_a_root(tmp_path) -> None:
    (tmp_path / "scripts").mkdir()
    script = tmp_path / "scripts" / "hop.xml"
    script.write_text("<runscript/>")
    for name in ("hop", "hop.xml", "scripts/hop.xml", str(script)):
        assert resolve_script(name, tmp_path) == script.resolve()
    with pytest.raises(RideError, match=r"unknown JSBSim script 'hopp'.*did you mean 'hop'"):
        resolve_script("hopp", tmp_path)


# ----------------------------------------------------------------- CLI
def _one_line_exit_2(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("qpwash: error:"), captured.err
    assert "Traceback" not in captured.err
    return err


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--dt", "0"], "--dt must be finite and > 0"),
        (["--dt", "-0.01"], "--dt must be finite and > 0"),
        (["--dt", "nan"], "--dt must be finite and > 0"),
        (["--duration", "0"], "--duration must be finite and > 0"),
        (["--start", "-1"], "--start must be finite and >= 0"),
    ],
)
def test_cli_bad_numbers(tmp_path, capsys, extra, match) -> None:
    out = tmp_path / "r.csv"
    assert match in _one_line_exit_2(capsys, ["ride", "jsbsim", "c1723", "-o", str(out), *extra])
    assert not out.exists()


def test_cli_bad_output(tmp_path, capsys) -> None:
    assert "must end in .csv" in _one_line_exit_2(
        capsys, ["ride", "jsbsim", "c1723", "-o", str(tmp_path / "r.txt")]
    )
    blocker = tmp_path / "file"
    blocker.write_text("")
    err = _one_line_exit_2(capsys, ["ride", "jsbsim", "c1723", "-o", str(blocker / "r.csv")])
    assert "exists and is not a directory" in err
    folder = tmp_path / "dir.csv"
    folder.mkdir()
    assert "is a directory" in _one_line_exit_2(capsys, ["ride", "jsbsim", "c1723", "-o", str(folder)])


def test_cli_without_jsbsim_names_the_extra(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "jsbsim", None)  # import jsbsim now raises ImportError
    with pytest.raises(JSBSimMissing, match=r'pip install -e "\.\[jsbsim\]"'):
        require_jsbsim()
    out = tmp_path / "r.csv"
    err = _one_line_exit_2(capsys, ["ride", "jsbsim", "c1723", "-o", str(out)])
    assert INSTALL_HINT in err and INSTALL_HINT == 'pip install -e ".[jsbsim]"'
    assert not out.exists()


def test_ride_help_lists_the_jsbsim_source(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["ride", "--help"])
    assert exc.value.code == 0
    assert "jsbsim" in capsys.readouterr().out
    for argv in (["ride"], ["ride", "xplane", "a"], ["ride", "jsbsim", "c1723"]):  # no source / no -o
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


# ----------------------------------------------------------------- committed rides
RIDES = Path(__file__).resolve().parents[1] / "experiments" / "rides"


@pytest.mark.parametrize("name", ["c1723", "b737-runway", "c1722", "rudder-kick"])
def test_committed_rides_load_as_pitch_surge_scenarios(name: str) -> None:
    table = pd.read_csv(RIDES / "rides.csv").set_index("ride")
    csv = RIDES / f"{name}.csv"
    assert csv.read_text().split("\n", 1)[0] == ",".join(COLUMNS)
    assert csv.stat().st_size < 3e6
    scenario = load_scenario(RIDES.parent / "scenarios" / f"jsbsim-{name}.toml")
    assert scenario.ride.N == table.loc[name, "N"] and scenario.dt == 0.01
    assert np.max(np.abs(scenario.ride.a_x)) == pytest.approx(table.loc[name, "max_abs_a_x"], rel=1e-6)
