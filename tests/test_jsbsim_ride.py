"""Rides from JSBSim itself: sign conventions on real flight, resampling, CLI, a scenario solve (a few seconds each)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from qpwash.cli import main
from qpwash.errors import RideError
from qpwash.jsbsim_ride import COLUMNS, jsbsim_ride
from qpwash.ride import ride_from_csv


def test_take_off_roll_has_positive_surge() -> None:
    ride = jsbsim_ride("scripts/c1723.xml", 0.01, duration=6.0)
    assert list(ride.columns) == list(COLUMNS)
    assert len(ride) == 601
    np.testing.assert_allclose(ride["t"], np.arange(601) * 0.01, atol=1e-12)
    before = ride[(ride.t > 0.5) & (ride.t < 2.5)]  # engine starting, brakes on: at rest
    assert before[["a_x", "a_z"]].abs().max().max() < 0.2
    roll = ride[ride.t > 4.0]  # full throttle on the runway
    assert roll["a_x"].min() > 1.0
    assert roll["a_z"].abs().max() < 0.3
    assert ride[["phi_dot", "theta_dot", "psi_dot"]].abs().max().max() < 0.2


def test_steady_level_cruise_has_no_acceleration() -> None:
    ride = jsbsim_ride("737_cruise", 0.01, start=6.0, duration=4.0)  # trimmed at 5 s
    assert len(ride) == 401
    # About 0.03 m/s^2 remain: the Coriolis acceleration of flight over the rotating Earth.
    assert ride[["a_x", "a_y", "a_z"]].abs().max().max() < 0.05
    assert ride[["phi_dot", "theta_dot", "psi_dot"]].abs().max().max() < 1e-3


def test_dt_changes_only_the_sampling() -> None:
    fine = jsbsim_ride("c1723", 0.01, duration=4.0)
    coarse = jsbsim_ride("c1723", 0.05, duration=4.0)
    assert len(coarse) == 81
    np.testing.assert_allclose(coarse["a_x"], fine["a_x"].to_numpy()[::5], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"script": "no_such_script"}, "unknown JSBSim script 'no_such_script'"),
        ({"script": "c1723", "dt": 0.0}, "dt must be finite and > 0"),
        ({"script": "rudder_kick", "duration": 30.0}, "before start \\+ duration = 30 s"),
        ({"script": "rudder_kick", "start": 50.0}, "start 50 s is not before the end"),
    ],
)
def test_errors(kwargs, match) -> None:
    with pytest.raises(RideError, match=match):
        jsbsim_ride(**kwargs)


def test_malformed_script_is_a_ride_error(tmp_path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<runscript")
    with pytest.raises(RideError, match="JSBSim could not run the script"):
        jsbsim_ride(bad)


def test_cli_writes_a_pitch_surge_ride_that_solves(tmp_path, capsys) -> None:
    ride_csv = tmp_path / "rides" / "c1723.csv"
    argv = ["ride", "jsbsim", "c1723", "-o", str(ride_csv), "--duration", "5"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "N = 500" in out and "created folder" in out
    assert ride_csv.read_text().splitlines()[0] == ",".join(COLUMNS)
    ride = ride_from_csv(ride_csv, 0.01)
    assert ride.N == 500 and np.max(ride.a_x) > 1.0
    scenario = tmp_path / "jsbsim.toml"
    scenario.write_text(
        'dt = 0.01\n[trajectory]\ncsv = "rides/c1723.csv"\n[vestibular]\npreset = "telban-cardullo"\n'
        '[simulator]\npreset = "eclipse-ii"\n[weights]\nQ = [1.0, 1.0]\nR = [1e-4, 1e-4]\n'
    )
    solved = tmp_path / "x.csv"
    assert main(["solve", str(scenario), "--solver", "piqp", "--form", "lifted", "-o", str(solved)]) == 0
    summary = json.loads(solved.with_suffix(".json").read_text())
    assert summary["status"] == "optimal" and summary["N"] == 500 and summary["cost"] > 0


def test_cli_unknown_script_is_one_line(tmp_path, capsys) -> None:
    out = tmp_path / "r.csv"
    assert main(["ride", "jsbsim", "c17233", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "did you mean 'c1723'" in err
    assert not out.exists()
