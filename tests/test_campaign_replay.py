"""``bench campaign replay`` and ``bench export`` on a run recorded through the wire."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _runs import wire_spin_check

from bench.cli import main

pytestmark = pytest.mark.slow

G_MPS2 = 9.80  # |gravity| at the default site, to 0.2 %


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    return wire_spin_check(tmp_path_factory, seed=4)


def test_replay_on_dask_reproduces_every_figure_of_a_recorded_run(wire_run, tmp_path,
                                                                   capsys) -> None:
    import pyarrow.parquet as pq

    run, res = wire_run
    out = tmp_path / "replayed"
    assert main(["campaign", "replay", str(run), "--out", str(out), "--workers", "1"]) == 0
    again = json.loads((out / "spin" / "result.json").read_text())
    assert again["spin_check"] == res["spin_check"]  # the same processing, bit for bit
    t = pq.read_table(out / "changes.parquet").to_pylist()
    figures = {r["figure"]: r for r in t}
    assert "spin_check.max_abs_difference_deg" in figures
    assert not any(r["changed"] for r in t), [r for r in t if r["changed"]]
    assert "0 changed" in (out / "changes.md").read_text()


def test_replay_and_export_refuse_a_run_without_imu_bytes(tmp_path, capsys) -> None:
    from bench.session import run_session

    d = tmp_path / "direct"
    run_session("spin-check", d, sets=["sim.transport=direct"], seed=1, sim=True, quiet=True)
    assert main(["campaign", "replay", str(d), "--out", str(tmp_path / "r")]) == 2
    assert "no IMU data" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    assert main(["export", str(d), "--format", "csv"]) == 2
    assert "no IMU data" in capsys.readouterr().err


def test_export_psins_and_csv_hold_the_recorded_increments(wire_run, tmp_path) -> None:
    from scipy.io import loadmat

    run, res = wire_run
    psins, plain = tmp_path / "psins", tmp_path / "csv"  # an export is never mixed
    assert main(["export", str(run), "--format", "psins", "--out", str(psins)]) == 0
    assert main(["export", str(run), "--format", "csv", "--out", str(plain)]) == 0
    mat = loadmat(psins / "imu.mat")
    imu, ts = mat["imu"], float(mat["ts"].squeeze())
    csv = np.loadtxt(plain / "imu.csv", delimiter=",", skiprows=1)
    n = res["imu"]["samples"]
    assert imu.shape == csv.shape and imu.shape[1] == 7
    assert (imu[:, 6] <= res["duration_s"] + 1e-9).sum() == n  # then the lead past the end
    assert ts == pytest.approx(1.0 / res["imu"]["rate_hz"])
    assert np.allclose(np.diff(imu[:, 6]), ts)
    # at rest in the first dwell the accelerometers read gravity: up is the r frame's y
    # and PSINS's z (right-front-up); the base is levelled to half a degree
    rest = slice(0, int(0.9 / ts))
    f_r = csv[rest, 3:6].sum(axis=0) / (csv[rest, 6][-1] - csv[rest, 6][0] + ts)
    f_rfu = imu[rest, 3:6].sum(axis=0) / (imu[rest, 6][-1] - imu[rest, 6][0] + ts)
    assert f_r[1] == pytest.approx(G_MPS2, rel=2e-3)
    assert f_rfu[2] == pytest.approx(G_MPS2, rel=2e-3)
    assert np.allclose(f_rfu, f_r[[2, 0, 1]])
    assert np.allclose(imu[:, :3], csv[:, [2, 0, 1]])
    # the table: each axis ends its turn where the spin check sent it
    table = np.loadtxt(plain / "table.csv", delimiter=",", skiprows=1)
    for axis in (1, 2):
        assert table[table[:, 1] == axis][-1, 2] == pytest.approx(90.0, abs=0.01)
    assert np.array_equal(mat["table"], table, equal_nan=True)
