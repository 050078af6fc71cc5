"""The Rerun recording: read back with RrdReader, entity paths, row counts, isolation."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from bench.live import LiveView
from drivers.imu.base import ImuBatch, ImuHealth


@pytest.fixture(autouse=True)
def strict_rerun():
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)


def _batch(start: int, n: int, rate_hz: float = 200.0) -> ImuBatch:
    index = np.arange(start, start + n, dtype=np.int64)
    dtheta = np.tile([1e-6, 2e-6, 3e-6], (n, 1)) * (1 + index[:, None] % 2)
    dv = np.tile([0.0, 9.8 / rate_hz, 0.0], (n, 1))
    return ImuBatch(index, dtheta, dv, np.full(n, 0x77, np.uint8), index % 128,
                    np.full(n, 25.0), rate_hz)


def _rows_by_entity(path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def _values(path, entity: str) -> np.ndarray:
    out = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and not chunk.is_static:
            rb = chunk.to_record_batch()
            col = rb.column("Scalars:scalars").to_pylist()
            out.extend(v[0] for v in col)
    return np.array(out)


def test_recording_has_stable_paths_and_decimated_rows(tmp_path):
    view = LiveView(tmp_path, imu_rate_hz=20.0)
    n_total = 0
    for _k in range(7):  # batch sizes that do not divide the decimation block
        b = _batch(n_total, 137)
        n_total += len(b)
        view.log_imu(b)
        view.log_table(b.time_s[-1], 1, 90.0, 89.5, 10.0)
        view.log_health(b.time_s[-1], ImuHealth(frames=n_total))
    view.log_estimates(4.0, "accel_bias_ug", ["x", "y", "z"], [80.1, 95.2, 70.3], [1, 2, 3])
    view.log_attitude(4.0, np.eye(3))
    view.log_nav_error(4.0, np.array([0.01, 0.0, -0.02]), 3.5)
    view.log_event(4.0, "phase fine-alignment")
    view.close()
    rows = _rows_by_entity(tmp_path / "recording.rrd")
    block = 200 // 20
    assert rows["/imu/gyro_deg_s/x"] == n_total // block
    assert rows["/imu/accel_mps2/z"] == n_total // block
    assert rows["/table/inner/angle_deg/demand"] == 7
    assert rows["/health/frames"] == 7
    for p in ("/estimates/accel_bias_ug/x/value", "/estimates/accel_bias_ug/x/upper",
              "/world/imu", "/nav/velocity_error_mps/north", "/nav/position_error_m",
              "/events"):
        assert p in rows, p
    upper = _values(tmp_path / "recording.rrd", "/estimates/accel_bias_ug/z/upper")
    assert upper[0] == pytest.approx(70.3 + 9.0)
    # block means: alternating 1x and 2x rates average to 1.5x, in deg/s
    gyro_x = _values(tmp_path / "recording.rrd", "/imu/gyro_deg_s/x")
    assert gyro_x[0] == pytest.approx(np.degrees(1.5e-6 * 200.0))


def test_attitudes_are_recorded_at_their_times_as_xyzw_quaternions(tmp_path):
    """The attitude goes out in columns: each row at its IMU time, body to N-U-E."""
    view = LiveView(tmp_path)
    yaw_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for k in range(5):
        view.log_attitude(4.0 + k, np.eye(3) if k % 2 == 0 else yaw_90)
    view.close()
    quats, times = [], []
    for chunk in RrdReader(tmp_path / "recording.rrd").stream():
        if chunk.entity_path == "/world/imu" and not chunk.is_static:
            rb = chunk.to_record_batch()
            quats += [q[0] for q in rb.column("Transform3D:quaternion").to_pylist()]
            times += [t.total_seconds() for t in rb.column("imu_time").to_pylist()]
    assert times == [4.0, 5.0, 6.0, 7.0, 8.0]
    half = np.sqrt(0.5)
    np.testing.assert_allclose(quats, [[0, 0, 0, 1], [0, 0, half, half]] * 2 + [[0, 0, 0, 1]],
                               atol=1e-7)


def test_connect_to_nothing_warns_and_keeps_the_file_complete(tmp_path, caplog):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    caplog.set_level(logging.WARNING, logger="bench.live")
    start = time.monotonic()
    view = LiveView(tmp_path, sink="connect", url=f"rerun+http://127.0.0.1:{port}/proxy")
    for k in range(50):
        view.log_imu(_batch(200 * k, 200))
    view.close()
    assert time.monotonic() - start < 5.0
    assert any("no Rerun viewer" in r.message for r in caplog.records)
    assert _rows_by_entity(tmp_path / "recording.rrd")["/imu/gyro_deg_s/y"] == 50 * 20


def test_bad_sink_name_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="live sink 'web'"):
        LiveView(tmp_path, sink="web")


def test_serve_binds_loopback_only_and_prints_the_url(tmp_path, capsys):
    view = LiveView(tmp_path, sink="serve")
    try:
        out = capsys.readouterr().out
        assert "web viewer at http://127.0.0.1:" in out
        assert view.viewer_url and view.viewer_url.startswith("rerun+http://127.0.0.1:")
        grpc_port = int(view.viewer_url.rsplit(":", 1)[1].split("/")[0])
        listening = _listening_addresses()
        assert ("127.0.0.1", grpc_port) in listening
        assert not any(port == grpc_port and host != "127.0.0.1" for host, port in listening)
        view.log_imu(_batch(0, 400))
    finally:
        view.close()
    assert _rows_by_entity(tmp_path / "recording.rrd")["/imu/gyro_deg_s/x"] == 40


def _listening_addresses() -> set[tuple[str, int]]:
    """(host, port) of listening IPv4 TCP sockets, from /proc/net/tcp."""
    out = set()
    with open("/proc/net/tcp") as f:
        next(f)
        for line in f:
            fields = line.split()
            if fields[3] != "0A":  # LISTEN
                continue
            hex_ip, hex_port = fields[1].split(":")
            ip = ".".join(str(int(hex_ip[i:i + 2], 16)) for i in (6, 4, 2, 0))
            out.add((ip, int(hex_port, 16)))
    return out


@pytest.mark.slow
def test_a_run_records_its_estimates_and_final_figures(tmp_path):
    """`bench run` (direct simulation): the recording holds the filter estimates with
    their bands over IMU time, and its final figures equal result.json's."""
    import json

    from bench.cli import main

    out = tmp_path / "run"
    assert main(["run", "self-calibration", "--sim", "--quiet", "--out", str(out),
                 "--set", "sim.transport=direct"]) == 0
    result = json.loads((out / "result.json").read_text())
    rrd = out / "recording.rrd"
    recorded = _values(rrd, "/result/calibration/accel_bias_ug/x")
    assert recorded[-1] == result["calibration"]["accel_bias_ug"]["x"]
    heading = _values(rrd, "/result/alignment/heading_deg")
    assert heading[-1] == result["alignment"]["heading_deg"]
    rows = _rows_by_entity(rrd)
    assert rows["/estimates/accel_bias_ug/x/value"] >= 200  # ~1 Hz over the run
    assert rows["/estimates/attitude_error_arcsec/u/upper"] >= 200
    # raw IMU rows: every sample, as 20 Hz block means of the 200 Hz stream
    assert rows["/imu/gyro_deg_s/x"] == result["imu"]["samples"] // 10


@pytest.mark.slow
def test_a_nav_trial_records_its_navigation_errors(tmp_path):
    from bench.cli import main

    out = tmp_path / "nav"
    assert main(["run", "nav-trial", "--sim", "--quiet", "--out", str(out),
                 "--set", "sim.transport=direct", "--set", "nav.duration_s=300"]) == 0
    rows = _rows_by_entity(out / "recording.rrd")
    # once per IMU second of navigation (the chain records its errors at 1 Hz)
    assert 250 <= rows["/nav/velocity_error_mps/north"] <= 320
    north = _values(out / "recording.rrd", "/nav/velocity_error_mps/north")
    assert np.all(np.abs(north) < 0.01)  # paper scenario, self-calibrated: mm/s level


@pytest.mark.parametrize("begun", [True, False])
def test_a_deferred_recording_keeps_every_row_logged_before_it_opened(tmp_path, begun):
    """Rows logged before ``begin`` (and a forced flush) wait in the buffers; a view
    never begun (a run that ended at bring-up) still writes them at close."""
    view = LiveView(tmp_path, deferred=True)
    assert not view._opened.is_set()  # nothing opened yet: no Rerun stream, no file
    for k in range(5):
        view.log_imu(_batch(200 * k, 200))
        view.log_health(float(k + 1), ImuHealth(frames=200 * (k + 1)))
    view.log_event(5.0, "a fault before the recording opened", level="WARN")
    if begun:
        view.begin()
        for k in range(5, 8):
            view.log_imu(_batch(200 * k, 200))
            view.log_health(float(k + 1), ImuHealth(frames=200 * (k + 1)))
    view.close()
    rows = _rows_by_entity(tmp_path / "recording.rrd")
    seconds = 8 if begun else 5
    assert rows["/imu/gyro_deg_s/x"] == 20 * seconds
    assert rows["/health/frames"] == seconds
    assert rows["/events"] == 1
    assert list(_values(tmp_path / "recording.rrd", "/health/frames")) == [
        200.0 * (k + 1) for k in range(seconds)]


@pytest.mark.parametrize("kind", ["deferred", "held"])
def test_logging_to_a_deferred_recording_needs_no_rerun_on_the_procedure_thread(tmp_path,
                                                                                kind):
    """Every log call of a run, the event lines too, only buffers: in a process that has
    not imported Rerun, a deferred view logs without importing it (a run's first event
    would otherwise wait for the opening thread's import), and the recording it then
    writes holds the lines. A held view imports it not even at a flush."""
    probe = (
        "import sys\n"
        "from pathlib import Path\n"
        "import numpy as np\n"
        "from bench.live import LiveView\n"
        "from drivers.imu.base import ImuBatch, ImuHealth\n"
        f"view = LiveView(Path({str(tmp_path)!r}), {kind}=True)\n"
        "view.log_event(0.0, 'start: a path')\n"
        "view.log_event(0.5, 'a warning', level='WARN')\n"
        "view.log_health(1.0, ImuHealth(frames=200))\n"
        "n = np.arange(200)\n"
        "view.log_imu(ImuBatch(n, np.zeros((200, 3)), np.zeros((200, 3)),\n"
        "                      np.full(200, 0x77, np.uint8), n % 128, np.full(200, 25.0),\n"
        "                      200.0))\n"
        "view.flush()\n"
        "print('rerun' in sys.modules, flush=True)\n"
        "view.begin()\n"
        "view.close()\n")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=120, check=True)
    assert p.stdout.split() == ["False"]
    rows = _rows_by_entity(tmp_path / "recording.rrd")
    assert rows["/events"] == 2 and rows["/health/frames"] == 1


def test_a_held_recording_opens_at_close_with_the_rows_of_a_streamed_one(tmp_path):
    """A held view (a lockstep simulation's) opens neither at ``begin`` nor at a flush:
    its flushes reduce the IMU batches to block means and keep them (no raw batch stays
    buffered), and its close writes the rows a view that streamed them wrote."""
    with pytest.raises(ValueError, match="viewer"):
        LiveView(tmp_path, sink="live", held=True)
    for name in ("held", "streamed"):
        view = LiveView(tmp_path / name, deferred=True, held=name == "held")
        view.begin()
        view.wait_open()
        for k in range(6):
            view.log_imu(_batch(150 * k, 150))  # blocks across batches and flushes
            view.log_health(float(k + 1), ImuHealth(frames=150 * (k + 1)))
            view.log_event(float(k), f"event {k}")
            view.flush()
            if name == "held":
                assert not view._opened.is_set() and view._imu_raw == []
                assert not (tmp_path / name / "recording.rrd").exists()
        view.close()
    held, streamed = tmp_path / "held" / "recording.rrd", tmp_path / "streamed" / "recording.rrd"
    assert _rows_by_entity(held) == _rows_by_entity(streamed)
    assert _rows_by_entity(held)["/imu/gyro_deg_s/x"] == 6 * 150 // 10
    for entity in ("/imu/gyro_deg_s/x", "/imu/accel_mps2/y", "/health/frames"):
        np.testing.assert_array_equal(_values(held, entity), _values(streamed, entity))


ASIDE_PROBE = """
import os, signal, sys
from pathlib import Path
import numpy as np
from bench.live import LiveView
from drivers.imu.base import ImuBatch, ImuHealth

def batch(start):
    n = np.arange(start, start + 200)
    return ImuBatch(n, np.full((200, 3), 1e-6), np.zeros((200, 3)),
                    np.full(200, 0x77, np.uint8), n % 128, np.full(200, 25.0), 200.0)

views = []
for name in ("kept", "killed"):
    view = LiveView(Path(sys.argv[1]) / name, deferred=True, held=True)
    for k in range(3):
        view.log_imu(batch(200 * k))
        view.log_health(float(k + 1), ImuHealth(frames=200 * (k + 1)))
    view.write_aside()  # the child takes these rows, the parent goes on
    print(view._aside is not None, flush=True)
    view.log_imu(batch(600))
    view.log_health(4.0, ImuHealth(frames=800))
    view.log_event(4.0, "after the fork")
    views.append(view)
os.kill(views[1]._aside[0], signal.SIGKILL)  # a writer that dies: dropped, no hang
for view in views:
    view.close()
print("rerun" in sys.modules, views[0].dropped, views[1].dropped, flush=True)
"""


def test_a_held_recording_is_written_by_a_child_while_the_parent_goes_on(tmp_path):
    """``write_aside`` forks a writer with the rows kept so far (the parent never imports
    Rerun); rows logged after it reach the file through the pipe at close; a writer
    that dies is reported dropped and close does not wait for it."""
    p = subprocess.run([sys.executable, "-c", ASIDE_PROBE, str(tmp_path)],
                       capture_output=True, text=True, timeout=120, check=True)
    assert p.stdout.split("\n")[:3] == ["True", "True", "False [] ['file']"]
    rrd = tmp_path / "kept" / "recording.rrd"
    rows = _rows_by_entity(rrd)
    assert rows["/imu/gyro_deg_s/x"] == 4 * 20 and rows["/events"] == 1
    assert list(_values(rrd, "/health/frames")) == [200.0, 400.0, 600.0, 800.0]
    assert "dropped: its writer ended with exit -9" in p.stderr


def test_a_writer_that_reads_nothing_is_killed_at_the_timeout():
    """More data than a pipe holds, to a child that never reads it: the send gives up
    and the child is killed once the timeout is over, not later."""
    import os

    from bench.live_sinks import finish_writer

    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: holds the pipe open and reads nothing
        time.sleep(30)
        os._exit(0)
    os.close(read_fd)
    t0 = time.monotonic()
    assert finish_writer(pid, write_fd, bytes(1 << 20), timeout_s=1.0) is None
    assert 1.0 <= time.monotonic() - t0 < 3.0


def test_a_held_recording_stays_in_this_process_once_rerun_runs_here(tmp_path):
    """With Rerun's runtime threads up, no writer is forked: close writes the file."""
    view = LiveView(tmp_path, deferred=True, held=True)
    view.log_health(1.0, ImuHealth(frames=200))
    view.write_aside()
    assert view._aside is None
    view.log_health(2.0, ImuHealth(frames=400))
    view.close()
    assert list(_values(tmp_path / "recording.rrd", "/health/frames")) == [200.0, 400.0]


def test_imu_block_means_are_the_same_across_batch_groups_and_flushes(tmp_path):
    """More batches than a reduction group, of a size that divides no block, with a
    flush between: every 10-sample block's mean once, at its last sample's time, equal
    to the mean of those samples."""
    from bench.live_sinks import IMU_GROUP_BATCHES

    rng = np.random.default_rng(3)
    view = LiveView(tmp_path, imu_rate_hz=20.0)
    batches, n_total = [], 0
    for k in range(3 * IMU_GROUP_BATCHES + 5):
        b = _batch(n_total, 37)
        b = ImuBatch(b.index, rng.normal(size=(37, 3)) * 1e-5, rng.normal(size=(37, 3)) * 1e-3,
                     b.status, b.counter, b.temperature_c, b.rate_hz)
        batches.append(b)
        n_total += 37
        view.log_imu(b)
        if k == IMU_GROUP_BATCHES + 7:
            view.flush()
    view.close()
    dth = np.concatenate([b.dtheta_rad for b in batches])
    m = n_total // 10 * 10
    want = dth[:m].reshape(-1, 10, 3).sum(axis=1) * (20.0 * 180.0 / np.pi)
    got = _values(tmp_path / "recording.rrd", "/imu/gyro_deg_s/y")
    assert got.shape == (m // 10,)
    assert np.allclose(got, want[:, 1], rtol=1e-14, atol=0.0)
