"""`bench run self-calibration --sim` end to end through the wire (kvh1750 and
scpi-table on loopback TCP), then `bench replay` of its raw data, bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys

import _forked
import pytest

from procedures.paper import TABLE4

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier


def bench(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", *args], capture_output=True,
                       text=True, timeout=timeout)


def test_self_calibration_through_the_wire_then_replay_bit_for_bit(tmp_path, selfcal_run):
    out = selfcal_run  # `bench run self-calibration --sim -q` (tests/hil/conftest.py)
    res = json.loads((out / "result.json").read_text())
    # cli.md header and health
    assert res["procedure"] == "self-calibration" and res["status"] == "completed"
    assert res["reason"] is None and res["backend"] == "sim"
    assert res["duration_s"] == 615.0
    assert res["imu"] == {"rate_hz": 200, "samples": 123000, "crc_errors": 0,
                          "lost_samples": 0, "invalid_samples": 0, "duplicates": 0}
    for f in ("config.toml", "raw/imu.bin", "raw/table.log", "raw/meta.json"):
        assert (out / f).is_file(), f
    # accuracy against the world's truth: at least the paper's (method.md, Tables 4-5)
    cal, truth = res["calibration"], res["truth"]["calibration"]
    for group, limit in TABLE4.items():
        for k, v in cal[group].items():
            assert abs(v - truth[group][k]) < limit, (group, k, v, truth[group][k])
    ali, tali = res["alignment"], res["truth"]["alignment"]
    assert abs(ali["heading_deg"] - tali["heading_deg"]) * 3600 < 0.48
    for k in ("pitch_deg", "roll_deg"):
        assert abs(ali[k] - tali[k]) * 3600 < 0.48
    # table log: every command stamped with IMU time, both axes stopped at the end
    log = (out / "raw" / "table.log").read_text().splitlines()
    stops = [line for line in log if ":stop " in line]
    assert [s.split()[2] for s in stops] == ["1", "2"]
    assert all(float(s.split()[0]) >= 615.0 for s in stops)

    rep = tmp_path / "replay"
    p = bench("replay", str(out), "--out", str(rep))
    assert p.returncode == 0, p.stderr
    again = json.loads((rep / "result.json").read_text())
    assert again["status"] == "completed" and again["imu"] == res["imu"]
    for group in ("calibration", "alignment"):
        assert again[group] == res[group]  # exact equality of every float
