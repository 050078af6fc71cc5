"""spin-check's verdict: each turn's summed gyro increments against the commanded turn,
on the simulated world's own increments (the table's trapezoids, Earth rate, the paper
errors), as wired and with the IMU's axes swapped or reversed."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bench.simulate import resolved_cfg, run_path
from drivers.imu.base import ImuBatch
from drivers.sim.imu_faults import ImuFaults
from procedures import spin_check


@pytest.fixture(scope="module")
def spin_run() -> tuple[dict, ImuBatch]:
    cfg = resolved_cfg("paper")
    batch, _, _ = run_path(cfg, spin_check.build_path(cfg))
    return cfg, batch


def _rewired(batch: ImuBatch, axes: str) -> ImuBatch:
    dth, dv = ImuFaults(axes=axes).remap(batch.dtheta_rad, batch.dv_mps)
    return ImuBatch(batch.index, dth, dv, batch.status, batch.counter, batch.temperature_c,
                    batch.rate_hz)


def _feed_in_pieces(chain: spin_check.Chain, batch: ImuBatch, n: int = 37) -> None:
    for start in range(0, len(batch), n):
        sl = slice(start, start + n)
        chain.feed(ImuBatch(batch.index[sl], batch.dtheta_rad[sl], batch.dv_mps[sl],
                            batch.status[sl], batch.counter[sl], batch.temperature_c[sl],
                            batch.rate_hz))


def test_each_turn_agrees_with_the_table_when_wired_right(spin_run):
    cfg, batch = spin_run
    chain = spin_check.make_chain(cfg)
    _feed_in_pieces(chain, batch)
    res = chain.result()["spin_check"]
    assert res["passed"] and len(res["turns"]) == 2
    inner, outer = res["turns"]
    # inner turn: about r's y; outer turn at inner 90 deg: b's x seen from r is r's z
    assert inner["measured_deg"]["y"] == pytest.approx(90.0, abs=0.05)
    assert outer["measured_deg"]["z"] == pytest.approx(90.0, abs=0.05)
    assert max(t["max_abs_difference_deg"] for t in res["turns"]) < 0.05
    assert res["max_abs_difference_deg"] < 0.05


@pytest.mark.parametrize(("axes", "turn", "gyro", "difference"), [
    ("yxz", "turn 1 (inner axis", "x", 90.0),    # x and y swapped: the inner turn shows on x
    ("x-yz", "turn 1 (inner axis", "y", -180.0),  # y reversed
    ("xy-z", "turn 2 (outer axis", "z", -180.0),  # z reversed: only the outer turn sees it
    ("zyx", "turn 2 (outer axis", "x", 90.0),     # x and z swapped
])
def test_a_swapped_or_reversed_axis_fails_naming_the_turn_and_the_gyro(
        spin_run, axes, turn, gyro, difference):
    cfg, batch = spin_run
    chain = spin_check.make_chain(cfg)
    with pytest.raises(spin_check.RotationMismatch) as info:
        _feed_in_pieces(chain, _rewired(batch, axes))
    msg = str(info.value)
    assert turn in msg and f"gyro {gyro} saw" in msg
    shown = float(re.search(r"difference ([-+][\d.]+) deg", msg).group(1))
    assert shown == pytest.approx(difference, abs=0.1), msg
    assert "\n" not in msg
    assert info.value.exit_code == 4
    res = chain.result()["spin_check"]  # the figures so far, for result.json
    assert not res["passed"]
    assert res["turns"][-1]["max_abs_difference_deg"] == pytest.approx(abs(difference),
                                                                         abs=0.1)


def test_a_dead_gyro_fails_and_a_small_error_passes(spin_run):
    cfg, batch = spin_run
    dead = batch.dtheta_rad.copy()
    dead[:, 1] = 0.0
    chain = spin_check.make_chain(cfg)
    with pytest.raises(spin_check.RotationMismatch, match="gyro y saw"):
        chain.feed(ImuBatch(batch.index, dead, batch.dv_mps, batch.status, batch.counter,
                            batch.temperature_c, batch.rate_hz))
    # a 0.5 % scale factor error (0.45 deg on a 90 deg turn) is within the 1 deg tolerance
    chain = spin_check.make_chain(cfg)
    chain.feed(ImuBatch(batch.index, batch.dtheta_rad * 1.005, batch.dv_mps, batch.status,
                        batch.counter, batch.temperature_c, batch.rate_hz))
    assert chain.result()["spin_check"]["passed"]


def test_axes_wiring_is_checked():
    from drivers.errors import UsageError

    for bad in ("xy", "xxz", "xyz-", "abc"):
        with pytest.raises(UsageError, match="x, y and z once each"):
            ImuFaults(axes=bad)
    d = np.arange(6.0).reshape(2, 3)
    assert np.array_equal(ImuFaults(axes="z-xy").remap(d, d)[0],
                          np.array([[2.0, -0.0, 1.0], [5.0, -3.0, 4.0]]))


def test_the_report_shows_the_verdict_and_each_turn_as_the_gyros_saw_it(spin_run):
    """report.md of a spin-check: passed with each turn within tolerance; with x and y
    swapped, FAILED, the inner turn out of tolerance and showing on gyro x."""
    from bench.report import render

    cfg, batch = spin_run
    good = spin_check.make_chain(cfg)
    _feed_in_pieces(good, batch)
    text = "\n".join(render({"procedure": "spin-check", "status": "completed",
                             **good.result()}))
    assert "## Spin check: passed" in text
    inner = next(ln for ln in text.splitlines() if ln.startswith("| turn 1"))
    cells = [c.strip() for c in inner.strip("|").split("|")]
    gyros = [float(v) for v in cells[1].split()]
    assert gyros[1] == pytest.approx(90.0, abs=0.05) and cells[2] == "0.000 90.000 0.000"
    assert cells[-1] == "yes"
    bad = spin_check.make_chain(cfg)
    with pytest.raises(spin_check.RotationMismatch):
        _feed_in_pieces(bad, _rewired(batch, "yxz"))
    text = "\n".join(render({"procedure": "spin-check", "status": "failed",
                             **bad.result()}))
    assert "## Spin check: FAILED" in text
    inner = next(ln for ln in text.splitlines() if ln.startswith("| turn 1"))
    cells = [c.strip() for c in inner.strip("|").split("|")]
    assert float(cells[1].split()[0]) == pytest.approx(90.0, abs=0.05)  # on gyro x
    assert cells[-1] == "NO"
