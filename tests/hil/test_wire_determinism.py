"""Deterministic simulation through the wire: the same seed and config give the same
bytes. `bench run self-calibration --sim` twice over kvh1750 + scpi-table on loopback
TCP, twice over can-imu + cia402 on virtual CAN buses, and `rotation-alignment` (a turn
at 0 s, its kvh1750 on a pty) twice; one run of each pair on a loaded host (the default
run: the busy host of tests/hil/_busy.py, shared with test_sim_under_load; the others: a
third process loading a core). The raw IMU recording, the raw table log and the figures
of result.json must be identical, and the streams must be the World's own samples from
slot 0 (a fresh World, encoded here), with every move sent at the sample where its
planned time is reached."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path as FsPath

import _forked
import numpy as np
import pytest
from _short_selfcal import SHORT_SELFCAL, SHORT_SELFCAL_SETS

from bench.settings import load_config
from drivers.imu import can_imu_codec, kvh1750
from drivers.sim.lockstep import default_lead_samples
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World
from procedures import alignment_paths

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

RATE_HZ = 200
SELF_CAL, ROTATION = alignment_paths.SELF_CALIBRATION, alignment_paths.ROTATION_ALIGNMENT
CASES = {  # procedure, bench run options, path settings
    "kvh1750-scpi": (SELF_CAL, [], {}),
    "canimu-cia402": (SELF_CAL, ["--set", "imu.protocol=can-imu", "--set",
                                 "table.protocol=cia402",
                                 # ~3 python-can messages a sample: the short path
                                 *(a for s in SHORT_SELFCAL_SETS for a in ("--set", s))],
                      SHORT_SELFCAL),
    # its first turn is due at 0 s: it must go out before the first sample; and its
    # kvh1750 on a pty (sim.imu_link), where the others have it on loopback TCP
    "rotation-alignment": (ROTATION, ["--set", "sim.imu_link=pty"], {}),
}


def run_bench(out: FsPath, procedure: str, extra: list[str], *, fresh: bool) -> dict:
    """A run in a new interpreter (``fresh``) or forked from pre-imported modules
    (tests/_forked.py): the pair differs in hash seed and import history too."""
    run = subprocess.run if fresh else _forked.run
    p = run([sys.executable, "-m", "bench", "run", procedure, "--sim", "-q",
             "--out", str(out), *extra], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads((out / "result.json").read_text())


def raw_imu(out: FsPath) -> bytes:
    raw = out / "raw"
    f = raw / "imu.bin" if (raw / "imu.bin").exists() else raw / "imu.log"
    return f.read_bytes()


def world_samples(out: FsPath, n: int):
    """The first n samples of a fresh World built from the run's resolved config."""
    cfg = load_config(str(out / "config.toml"))
    return World(SimSettings.from_config(cfg)).step(n)


@pytest.mark.parametrize("case", list(CASES))
def test_wire_runs_are_byte_identical_under_load(tmp_path, case, request):
    procedure, extra, settings = CASES[case]
    if case == "kvh1750-scpi":  # the default run, quiet and busy: made once per session
        for name, fixture in (("a", "selfcal_run"), ("b", "selfcal_busy_run")):
            shutil.copytree(request.getfixturevalue(fixture), tmp_path / name)
        a, b = (json.loads((tmp_path / n / "result.json").read_text()) for n in "ab")
    else:
        a = run_bench(tmp_path / "a", procedure, extra, fresh=True)
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            b = run_bench(tmp_path / "b", procedure, extra, fresh=False)
        finally:
            hog.kill()
            hog.wait()
    assert a["status"] == b["status"] == "completed"

    # the same bytes: raw IMU stream (CAN: frames with their simulated time stamps and a
    # per-process channel name) and every table exchange with its IMU time stamp
    imu_a, imu_b = raw_imu(tmp_path / "a"), raw_imu(tmp_path / "b")
    assert imu_a == imu_b
    table_a = (tmp_path / "a" / "raw" / "table.log").read_bytes()
    assert table_a == (tmp_path / "b" / "raw" / "table.log").read_bytes()
    # the same figures, bit for bit (json round-trips a float exactly)
    for group in ("imu", "calibration", "alignment", "compensation", "truth"):
        assert a.get(group) == b.get(group), group
    assert a["alignment"] and a["compensation"]

    # the recording ends at the lockstep horizon: the path's samples plus the lead
    path = alignment_paths.PATHS[procedure](load_config(str(tmp_path / "a" / "config.toml")))
    start_s = min(s.at_s for s in path.steps)
    n_path = int(round(path.duration_s * RATE_HZ))
    n_total = n_path + default_lead_samples(RATE_HZ)
    assert a["imu"]["samples"] == n_path
    # independent reference: before the first move the world's samples do not depend on
    # the table, so the stream's first seconds are a fresh World's slots 0.. encoded
    n_ref = int(start_s * RATE_HZ)
    ref = world_samples(tmp_path / "a", n_ref)
    if "can" not in case:
        assert len(imu_a) == n_total * kvh1750.FRAME_LEN
        want = kvh1750.Encoder(RATE_HZ).encode(ref.dtheta_rad, ref.dv_mps)
        assert imu_a[:len(want)] == want
    else:
        lines = imu_a.decode("ascii").splitlines()
        assert len(lines) == 3 * n_total
        frames = [re.match(r"\(([\d.]+)\) \S+ ([0-9A-F]+)#([0-9A-F]+)", ln).groups()
                  for ln in lines[:3 * n_ref]]
        want = can_imu_codec.Encoder().encode(ref.dtheta_rad, ref.dv_mps)
        assert [(int(i, 16), bytes.fromhex(d)) for _, i, d in frames] == \
            [(m.arbitration_id, bytes(m.data)) for m in want]
        # each frame stamped with its sample's end, (slot + 1) / rate
        stamps = np.array([float(t) for t, _, _ in frames])
        assert np.array_equal(stamps, np.repeat(np.arange(1, n_ref + 1) / RATE_HZ, 3))

    # every move goes out at the first sample at or after its planned time (scpi
    # ":demand:delta", CiA 402 a target position 0x607A then the set-point)
    move = " write 0x607A:" if "can" in case else ":demand:"
    sent = [float(line.split()[0]) for line in table_a.decode().splitlines() if move in line]
    planned = [math.ceil(s.at_s * RATE_HZ - 1e-6) / RATE_HZ for s in path.steps]
    assert sent == pytest.approx(planned, abs=1e-6)
