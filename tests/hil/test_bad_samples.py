"""Bad samples through the CLI: a frame with a good CRC but a NaN value or its own status
flagging a sensor invalid, a repeated frame, a counter outside the protocol's range.
They are data health, never an internal error: counted (``invalid_samples``,
``duplicates``), kept out of the filters (bridged like a lost sample), and beyond the
loss tolerance a hardware fault (exit 4) naming the sensors and the IMU time."""

from __future__ import annotations

import array
import fcntl
import json
import os
import re
import select
import subprocess
import sys
import termios
import threading
import time
import tty

import _forked
import numpy as np
import pytest

from drivers.imu import kvh1750
from drivers.imu.crc import crc32_mpeg2_rows

BENCH = [sys.executable, "-m", "bench"]
SPIN = ["run", "spin-check", "--sim", "-q"]


def _strict(text: str) -> dict:
    def refuse(name: str) -> None:
        raise AssertionError(f"not strict JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def _fix_crc(frames: np.ndarray) -> None:
    frames[:, 32:36] = crc32_mpeg2_rows(frames[:, :32]).astype(">u4").view(
        np.uint8).reshape(-1, 4)


def crafted_stream() -> tuple[bytes, dict]:
    """100 sample slots of kvh1750: 3 with a NaN gyro, 2 flagged invalid by their status,
    slot 30 repeated twice, slot 40 replaced by a frame with counter 200 (valid CRC)."""
    rng = np.random.default_rng(3)
    n = 100
    frames = np.frombuffer(kvh1750.encode(rng.normal(0, 1e-5, (n, 3)),
                                          rng.normal(0, 0.05, (n, 3)), 200.0),
                           np.uint8).reshape(n, 36).copy()
    frames[10:13, 4:8] = np.frombuffer(np.array(np.nan, ">f4").tobytes(), np.uint8)
    frames[20:22, 28] = 0x07               # accels x/y/z not valid
    frames[40, 29] = 200
    _fix_crc(frames)
    rows = list(frames[:31]) + [frames[30], frames[30]] + list(frames[31:])
    return b"".join(r.tobytes() for r in rows), {"invalid_samples": 5, "duplicates": 2,
                                                 "frames": 94, "lost_samples": 1,
                                                 "slots": 100}


def serve_once(data: bytes) -> tuple[str, threading.Thread]:
    """A mute IMU on a pty: once a reader has the port, the bytes, then end of stream."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)

    def run() -> None:
        p = select.poll()
        p.register(master, select.POLLHUP)
        deadline = time.monotonic() + 30
        while p.poll(50) and time.monotonic() < deadline:  # POLLHUP: nobody has it open
            time.sleep(0.02)
        time.sleep(1.0)  # past pyserial's input flush at open, on a loaded host too
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(master, view[:1024]):]
            except BlockingIOError:
                time.sleep(0.005)
            time.sleep(0.002)
        # end of stream only once the reader has taken every byte: closing the master
        # hangs the pty up, and a hang-up discards what is still queued for the reader
        # (a loaded host may be a second late loading the decoder)
        probe = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            queued = array.array("i", [0])
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                fcntl.ioctl(probe, termios.FIONREAD, queued)
                if not queued[0]:
                    break
                time.sleep(0.01)
        finally:
            os.close(probe)
        time.sleep(0.2)
        os.close(master)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return path, t


def test_imu_read_counts_bad_samples_and_prints_strict_json():
    data, want = crafted_stream()
    port, t = serve_once(data)
    p = _forked.run(BENCH + ["imu", "read", "--port", port, "--protocol", "kvh1750",
                             "--rate", "200", "--seconds", "10", "--timeout", "5",
                             "--json"], capture_output=True, text=True, timeout=60)
    t.join(10)
    assert p.returncode == 0, p.stderr
    out = _strict(p.stdout)
    for key, value in want.items():
        assert out[key] == value, (key, out)
    assert out["crc_errors"] == 0
    assert all(np.isfinite(out["mean_gyro_rad_s"])) and all(np.isfinite(out["mean_accel_mps2"]))


@pytest.mark.parametrize("option", ["--seconds", "--rate", "--timeout"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_imu_read_refuses_non_finite_numbers(option, value):
    p = _forked.run(BENCH + ["imu", "read", "--port", "loop://", f"{option}={value}"],
                    capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    err = p.stderr.strip()
    assert len(err.splitlines()) == 1 and option in err and "Traceback" not in err


def _result(out) -> dict:
    return json.loads((out / "result.json").read_text())


def test_nan_samples_and_duplicates_are_bridged_and_counted(tmp_path):
    out = tmp_path / "run"
    p = _forked.run(BENCH + SPIN + ["--out", str(out), "--set",
                                    "sim.faults.imu_nan_rate=0.002", "--set",
                                    "sim.faults.imu_duplicate_rate=0.01"],
                    capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    res = _result(out)
    imu = res["imu"]
    assert res["status"] == "completed"
    assert imu["invalid_samples"] > 0 and imu["duplicates"] > 0
    assert imu["lost_samples"] == 0 and imu["crc_errors"] == 0
    # every slot is a sample or an invalid one; the invalid ones never reach the chain
    assert imu["samples"] + imu["invalid_samples"] == round(res["duration_s"] * 200)
    assert res["spin_check"]["max_abs_difference_deg"] < 0.1   # finite and right
    # the recording replays to the same counts and figures
    rep = tmp_path / "replay"
    r = _forked.run(BENCH + ["replay", str(out), "--out", str(rep)],
                    capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    again = _result(rep)
    assert again["imu"] == imu and again["spin_check"] == res["spin_check"]


def _fault_run(out, busy: bool):
    """The invalid-sample fault run (with a busy process alongside if ``busy``): its
    exit, message (without the port and the result path), result.json (without
    started_at) and raw recording."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
    try:
        p = _forked.run(BENCH + SPIN + ["--out", str(out), "--set",
                                        "sim.faults.imu_invalid_rate=0.5"],
                        capture_output=True, text=True, timeout=300)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    assert "Traceback" not in p.stderr
    res = _result(out)
    res.pop("started_at", None)
    line = p.stderr.strip().splitlines()[-1].split(" (result in ")[0]
    pty_name = re.compile(r"/dev/pts/\d+|socket://127\.0\.0\.1:\d+")  # fresh each run
    return (p.returncode, pty_name.sub("PTY", line), pty_name.sub("PTY", json.dumps(res)),
            (out / "raw" / "imu.bin").read_bytes(), (out / "raw" / "table.log").read_text())


@pytest.mark.slow
def test_invalid_samples_beyond_the_tolerance_stop_the_run_at_the_same_sample_every_time(
        tmp_path):
    """A fault naming the sensors and the IMU time; judged at the sample where the
    tolerance is passed, with the lockstep lead taken in before the stop, so the stop
    sample, the message, the counts and the raw recording do not depend on how the
    stream was cut into reads (here: a quiet run against one with a busy process)."""
    quiet = _fault_run(tmp_path / "quiet", busy=False)
    code, err, res_text, _, table_log = quiet
    assert code == 4
    assert "invalid" in err and "gyro x, gyro y, gyro z" in err and "IMU time" in err
    assert "of 44 sample slots lost or invalid" in err
    res = json.loads(res_text)
    assert res["status"] == "failed" and res["imu"]["invalid_samples"] > 20
    assert len([line for line in table_log.splitlines() if ":stop" in line]) == 2
    assert _fault_run(tmp_path / "busy", busy=True) == quiet
    # the replay stops at the run's sample, for the run's reason, with the run's figures
    # (the recording holds the lockstep lead beyond it)
    rep = tmp_path / "replay"
    r = _forked.run(BENCH + ["replay", str(tmp_path / "quiet"), "--out", str(rep)],
                    capture_output=True, text=True, timeout=300)
    assert r.returncode == 4, r.stderr
    again = _result(rep)
    stop = re.search(r"(\d+ of \d+ sample slots lost or invalid .* by IMU time [\d.]+ s, "
                     r"beyond the tolerance of \d+)", res["reason"])
    assert stop is not None and stop.group(1) in again["reason"], again["reason"]
    assert again["status"] == "failed" and "raw/imu.bin" in again["reason"]
    assert (again["imu"], again["spin_check"], again["duration_s"]) == \
        (res["imu"], res["spin_check"], res["duration_s"])
