"""Every IMU codec and table protocol through `bench run` on simulated hardware: the
11 s spin-check turns each axis 90 deg and compares the integrated gyro rotation with
the gimbal's C_r^b, so the bytes really carried the motion the table made."""

from __future__ import annotations

import json
import sys

import _forked
import pytest

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier


@pytest.mark.parametrize("imu, table", [("stim300", "scpi-table"), ("can-imu", "cia402"),
                                        ("kvh1750", "cia402")])
def test_spin_check_through_each_protocol(tmp_path, imu, table):
    out = tmp_path / "run"
    proc = _forked.run(
        [sys.executable, "-m", "bench", "run", "spin-check", "--sim", "--out", str(out),
         "--set", f"imu.protocol={imu}", "--set", f"table.protocol={table}"],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "completed"
    assert result["imu"]["samples"] == 2200
    assert result["imu"]["crc_errors"] == 0 and result["imu"]["lost_samples"] == 0
    # 90 deg about each axis in turn, sensed by the gyros; the paper-scenario scale
    # factors and misalignments (~100 ppm, ~30") allow a few hundredths of a degree
    assert result["spin_check"]["max_abs_difference_deg"] < 0.1
    # the last commands stop both axes: scpi ":stop <axis>", CiA 402 controlword with
    # the halt bit (0x10F = 271) on both nodes
    last = (out / "raw" / "table.log").read_text().splitlines()[-2:]
    if table == "scpi-table":
        assert all(":stop" in line for line in last), last
    else:
        assert all("0x6040:00=271" in line for line in last), last
