"""Flight-log schema and loader, ionocraft fit-model, and the demo's flight.csv."""

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from ionocraft.models import Transitions
from ionocraft.models.logs import (
    CSV_COLUMNS,
    FlightLogError,
    fit_flight_logs,
    load_flight_log,
    read_flight_log,
    write_flight_log,
)

TINY = {"hidden": 16, "layers": 1}
TINY_TRAIN = {"epochs": 2}


def _flight(rng, t=60):
    x = np.zeros((t + 1, 12))
    x[:, 3:6] = np.cumsum(rng.normal(scale=0.01, size=(t + 1, 3)), axis=0)
    x[:, 9:12] = rng.normal(scale=0.1, size=(t + 1, 3))
    x[:, 0:3] = rng.normal(size=(t + 1, 3))
    u = rng.uniform(0, 5e-4, size=(t, 4))
    return x, u


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_write_then_load_round_trip(tmp_path, rng, suffix):
    x, u = _flight(rng)
    path = write_flight_log(tmp_path / f"f{suffix}", x, u, 0.01)
    tr = load_flight_log(path)
    assert isinstance(tr, Transitions) and len(tr) == 60
    np.testing.assert_allclose(tr.states, x[:-1], rtol=1e-15, atol=0)
    np.testing.assert_allclose(tr.next_states, x[1:], rtol=1e-15, atol=0)
    np.testing.assert_allclose(tr.actions, u, rtol=1e-15, atol=0)
    log = read_flight_log(path)
    assert log.dt_s == pytest.approx(0.01)
    assert len(load_flight_log(path, drop_final=True)) == 59


def test_csv_header_is_the_documented_schema(tmp_path, rng):
    x, u = _flight(rng, 5)
    path = write_flight_log(tmp_path / "f.csv", x, u, 0.01, comment="robot 7\npreset paper")
    lines = path.read_text().splitlines()
    assert lines[0] == "# robot 7" and lines[1] == "# preset paper"
    assert lines[2].split(",") == list(CSV_COLUMNS)
    assert CSV_COLUMNS[0] == "t_s" and CSV_COLUMNS[12] == "omega_z_rad_s"
    assert CSV_COLUMNS[-4:] == ("F1_N", "F2_N", "F3_N", "F4_N")
    assert lines[-1].endswith(",,,,")  # the final state has no force after it


def test_csv_units_by_suffix_and_optional_position(tmp_path):
    """Degrees, deg/s and mN columns are converted; an IMU-only log (no position or
    velocity) loads with those states NaN; column order is free, other columns ignored."""
    rows = ["battery_V,t_s,psi_deg,theta_deg,phi_deg,omega_x_deg_s,omega_y_deg_s,"
            "omega_z_deg_s,F1_mN,F2_mN,F3_mN,F4_mN"]
    for k in range(4):
        rows.append(f"3.7,{0.01 * k},190,{k},0,10,0,0,0.5,0.5,0.25,0.25")
    rows[-1] = rows[-1].rsplit(",", 4)[0] + ",,,,"
    p = tmp_path / "imu.csv"
    p.write_text("\n".join(rows) + "\n")
    log = read_flight_log(p)
    assert log.missing_states() == ["X", "Y", "Z", "v_x", "v_y", "v_z"]
    assert log.states[2, 4] == pytest.approx(math.radians(2))
    assert log.states[0, 9] == pytest.approx(math.radians(10))
    assert log.states[0, 3] == pytest.approx(math.radians(190))
    np.testing.assert_allclose(log.actions[0], [5e-4, 5e-4, 2.5e-4, 2.5e-4])


def test_yaw_is_unwrapped(tmp_path, rng):
    x, u = _flight(rng, 20)
    x[:, 3] = np.linspace(3.0, 3.6, 21)
    wrapped = x.copy()
    wrapped[:, 3] = (wrapped[:, 3] + np.pi) % (2 * np.pi) - np.pi
    log = read_flight_log(write_flight_log(tmp_path / "f.npz", wrapped, u, 0.01))
    np.testing.assert_allclose(log.states[:, 3], x[:, 3], atol=1e-12)


def _csv(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("mutate, message", [
    (lambda h, r: (h.replace("theta_rad", "theta"), r), "missing column theta_rad"),
    (lambda h, r: (h.replace("F3_N", "F3_kN"), r), "F3_kN"),
    (lambda h, r: (h, [r[0], r[1].replace("0.01,", "0.013,", 1), *r[2:]]), "not uniform"),
    (lambda h, r: (h, [r[0], r[1].replace(",0.0,", ",abc,", 1), *r[2:]]), "'abc'"),
    (lambda h, r: (h, [r[0], r[1].rsplit(",", 1)[0] + ",", *r[2:]]), "F4_N"),
])
def test_csv_errors_name_file_and_column(tmp_path, rng, mutate, message):
    x, u = _flight(rng, 5)
    good = write_flight_log(tmp_path / "good.csv", x, u, 0.01).read_text().splitlines()
    header, rows = mutate(good[0], good[1:])
    p = _csv(tmp_path, "\n".join([header, *rows]) + "\n")
    with pytest.raises(FlightLogError) as err:
        read_flight_log(p)
    assert str(p) in str(err.value) and message in str(err.value)


def test_npz_errors(tmp_path, rng):
    x, u = _flight(rng, 5)
    units = ["m"] * 3 + ["rad"] * 3 + ["m/s"] * 3 + ["rad/s"] * 3 + ["N"] * 4
    p = tmp_path / "a.npz"
    np.savez(p, states=x, actions=u, dt_s=0.01)
    with pytest.raises(FlightLogError, match="missing array.*units"):
        read_flight_log(p)
    np.savez(p, states=x[:, :6], actions=u, dt_s=0.01, units=units)
    with pytest.raises(FlightLogError, match=r"states: expected shape \(T \+ 1, 12\)"):
        read_flight_log(p)
    bad = list(units)
    bad[4] = "furlongs"
    np.savez(p, states=x, actions=u, dt_s=0.01, units=bad)
    with pytest.raises(FlightLogError, match=r"units\[4\] \(theta\).*furlongs"):
        read_flight_log(p)
    deg = list(units)
    deg[3:6] = ["deg"] * 3
    np.savez(p, states=x, actions=u, dt_s=0.01, units=deg)
    np.testing.assert_allclose(read_flight_log(p).states[:, 4], np.radians(x[:, 4]))
    with pytest.raises(FileNotFoundError, match="no such flight log"):
        read_flight_log(tmp_path / "nope.csv")
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(FlightLogError, match="use .csv or .npz"):
        read_flight_log(tmp_path / "x.txt")


def test_demo_flight_loads_and_fits_a_tiny_model(tmp_path):
    """The demo writes its flight in the schema; the loader reads it back and a tiny model
    trains on it, scored by held-out k-step rollouts."""
    from ionocraft.cli import main

    out = tmp_path / "demo"
    with redirect_stdout(io.StringIO()):
        assert main(["demo", "--seconds", "1.5", "--out", str(out)]) == 0
    log = read_flight_log(out / "flight.csv")
    assert log.dt_s == pytest.approx(0.01)
    assert np.isfinite(log.states).all() and np.isfinite(log.actions).all()
    assert log.actions.max() == pytest.approx(5e-4)
    tr = load_flight_log(out / "flight.csv")
    assert len(tr) == log.n_transitions > 100
    fit = fit_flight_logs([out / "flight.csv"], horizons=(1, 5), model_overrides=TINY,
                          train_overrides=TINY_TRAIN)
    ms = fit.errors
    assert ms["horizons"] == [1, 5] and set(ms["groups"]) == {"angles", "rates"}
    assert ms["groups"]["angles"]["unit"] == "deg"
    for g in ms["groups"].values():
        assert all(np.isfinite(g["model"])) and all(np.isfinite(g["persistence"]))
    assert ms["windows"][0] == fit.report["logs"][0]["test_transitions"]
    assert (out / "attitude_loop.png").is_file()


def test_fit_model_cli(tmp_path, rng):
    from ionocraft.cli import main
    from ionocraft.models import load_dynamics

    logs = []
    for i in range(2):
        x, u = _flight(rng, 80)
        logs.append(str(write_flight_log(tmp_path / f"f{i}.npz", x, u, 0.01)))
    out = tmp_path / "model"
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["fit-model", *logs, "--out", str(out), "--epochs", "1", "--hidden",
                     "8", "--layers", "1", "--horizons", "1,10", "--json"]) == 0
    rep = json.loads(buf.getvalue())
    assert [lg["test_transitions"] for lg in rep["logs"]] == [16, 16]  # newest 20 % each
    assert rep["multistep"]["horizons"] == [1, 10]
    assert json.loads((out / "fit_report.json").read_text())["profile"] == "published"
    dyn = load_dynamics(out / "model")
    assert dyn.n_robots == 1
    # a profile that needs position cannot fit an IMU-only log
    imu = tmp_path / "imu.csv"
    x, u = _flight(rng, 30)
    write_flight_log(imu, x, u, 0.01)
    text = imu.read_text().splitlines()
    keep = [i for i, c in enumerate(text[0].split(",")) if not c.startswith(("X", "Y", "Z"))]
    imu.write_text("\n".join(",".join(r.split(",")[i] for i in keep) for r in text) + "\n")
    err = io.StringIO()
    from contextlib import redirect_stderr

    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        assert main(["fit-model", str(imu), "--profile", "full_state", "--epochs", "1",
                     "--out", str(tmp_path / "m2")]) == 2
    assert "needs the states X, Y, Z" in err.getvalue() and str(imu) in err.getvalue()


def test_fit_model_reads_an_mbrl_runs_own_flights(tmp_path):
    """Issue 31: an MBRL run's flights/trial_K.npz is read as one flight log per robot (the
    finite states up to each robot's stop), so fit-model takes the run's data as it is."""
    from ionocraft.experiments.mbrl import run_experiment
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.models.logs import fit_flight_logs, read_flight_logs
    from ionocraft.runs import RunLayout, load_flights

    cfg = MBRLConfig.from_dict({"n_robots": 2, "n_trials": 1, "max_steps": 40,
                                "planner": {"n_candidates": 8, "horizon": 2},
                                "train": {"epochs": 1}})
    out = run_experiment(cfg, tmp_path / "run", references=[])
    path = RunLayout(out).trial_flights(0)
    logs = read_flight_logs(path)
    fl = load_flights(path)
    assert len(logs) == 2
    for j, lg in enumerate(logs):
        n = int(fl.valid_steps()[j])
        np.testing.assert_array_equal(lg.states, fl.states[j, : n + 1])
        np.testing.assert_array_equal(lg.actions, fl.actions[j, :n])
        assert lg.dt_s == fl.control_dt_s and str(lg.path).endswith(f"[robot {j}]")
    fit = fit_flight_logs([path, RunLayout(out).trial_flights(1)], horizons=(1, 5),
                          train_overrides={"epochs": 1})
    assert len(fit.report["logs"]) == 4
