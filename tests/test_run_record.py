"""The run directory as a record a lab can trust, through the CLI (issue 11 items 1-3
and 8): result.json says ``running`` before any device opens, a killed run replays as
``aborted``, a replay that cannot compute still writes its result, runs are never mixed
into one directory, and every file-level user error is one line with exit 2."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import _forked
import pytest
from _cli import one_line_error
from _runs import recorded_dir

TIMEOUT_S = 180


def bench(*args: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", *args], capture_output=True,
                       text=True, timeout=timeout)


def result(out: Path) -> dict:
    return json.loads((out / "result.json").read_text())


def _listener() -> socket.socket:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    s.settimeout(TIMEOUT_S)
    return s


@pytest.mark.slow
def test_running_record_exists_before_the_imu_opens_and_a_kill_replays_aborted(tmp_path):
    """Real-hardware mode against a test-owned TCP endpoint: the moment the bench
    connects to "the IMU", result.json already says running, with the procedure, the
    start time and the resolved config. kill -9 then leaves a directory that replays."""
    imu, table = _listener(), _listener()
    out = tmp_path / "run"
    p = _forked.Popen([sys.executable, "-m", "bench", "run", "spin-check", "-q",
                       "--out", str(out),
                       "--set", f"imu.port=socket://127.0.0.1:{imu.getsockname()[1]}",
                       "--set", f"table.port=socket://127.0.0.1:{table.getsockname()[1]}",
                       "--set", "table.timeout_s=30"],
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        conn, _ = imu.accept()  # the IMU driver opens its port
        res = result(out)
        assert res["status"] == "running" and res["procedure"] == "spin-check"
        assert res["backend"] == "hardware" and res["started_at"].endswith("+00:00")
        assert res["config"]["imu"]["port"].endswith(str(imu.getsockname()[1]))
        assert (out / "config.toml").is_file()
        assert json.loads((out / "raw" / "meta.json").read_text())["procedure"] == "spin-check"
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        conn.close()
    finally:
        if p.poll() is None:
            p.kill()
        imu.close()
        table.close()
    assert result(out)["status"] == "running"  # what a kill leaves: still self-describing
    rep = tmp_path / "replay"
    r = bench("replay", str(out), "--out", str(rep))
    assert r.returncode == 0, r.stderr
    again = result(rep)
    assert again["status"] == "aborted" and again["procedure"] == "spin-check"
    assert again["reason"].startswith("the run ended without a result (killed?) at IMU "
                                      "time 0.000 s")
    assert again["imu"]["samples"] == 0 and again["started_at"] == res["started_at"]


@pytest.mark.slow
def test_a_replay_that_cannot_compute_writes_failed_with_the_reason(tmp_path):
    """A self-calibration whose IMU falls silent at 20 s (coarse alignment needs 305 s):
    its replay cannot compute, and says so in result.json (exit 4, the chain's code)."""
    out = tmp_path / "run"
    p = bench("run", "self-calibration", "--sim", "-q", "--out", str(out),
              "--set", "sim.faults.imu_silence_at_s=20",
              "--set", "sim.faults.imu_silence_s=5")
    assert p.returncode == 4, p.stderr
    assert result(out)["status"] == "failed"
    rep = tmp_path / "replay"
    r = bench("replay", str(out), "--out", str(rep))
    assert r.returncode == 4, r.stderr
    assert "Traceback" not in r.stderr
    again = result(rep)
    assert again["status"] == "failed"
    assert "coarse alignment needs 305" in again["reason"]
    t_end = float(re.search(r"recording ends at IMU time ([\d.]+) s", again["reason"]).group(1))
    assert 19.0 <= t_end <= 20.5 and again["duration_s"] == t_end
    assert (rep / "report.md").is_file()


def test_out_into_a_non_empty_directory_is_refused_before_anything_opens(tmp_path):
    out = tmp_path / "used"
    out.mkdir()
    (out / "notes.txt").write_text("an earlier run's directory\n")
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out))
    one_line_error(p, str(out), "not empty")
    assert sorted(f.name for f in out.iterdir()) == ["notes.txt"]  # nothing written


def test_replay_onto_its_own_directory_is_refused(tmp_path):
    run = recorded_dir(tmp_path)
    before = sorted(f.name for f in run.iterdir())
    one_line_error(bench("replay", str(run), "--out", str(run)), str(run), "own directory")
    assert sorted(f.name for f in run.iterdir()) == before


@pytest.mark.parametrize("what, garble", [
    ("config.toml", b"[imu\nrate_hz = "),
    ("config.toml", b""),
    ("config.toml", b"\xff\xfe[\x00i\x00"),
    ("raw/meta.json", b"{\"protocol\": \"kvh17"),
    ("result.json", b"{\"procedure\": \"spin-check\", \"status\""),
    ("result.json", b"[1, 2]"),
])
def test_garbled_or_empty_files_of_a_replayed_run_exit_2(tmp_path, what, garble):
    run = recorded_dir(tmp_path)
    (run / what).write_bytes(garble)
    one_line_error(bench("replay", str(run), "--out", str(tmp_path / "rep")),
                    what.split("/")[-1])
    assert not (tmp_path / "rep").exists()


def _config_cases(tmp_path: Path) -> dict[str, list[str]]:
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)))
    latin = tmp_path / "latin1.toml"
    latin.write_bytes("[site]\n# Peking, 39.9\u00b0 N\nlatitude_deg = 39.9\n".encode("latin-1"))
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    return {"binary": [str(binary), "binary"], "latin1": [str(latin), "UTF-8"],
            "directory": [str(folder), "directory"]}


@pytest.mark.parametrize("case", ["binary", "latin1", "directory"])
def test_unreadable_config_files_exit_2(tmp_path, case):
    path, word = _config_cases(tmp_path)[case]
    p = bench("run", "spin-check", "--sim", "-q", "--config", path,
              "--out", str(tmp_path / "o"))
    one_line_error(p, path, word)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case", ["file", "under-a-file", "unwritable"])
def test_out_that_cannot_hold_a_run_exits_2(tmp_path, case):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    if case == "file":
        out, word = a_file, "is a file"
    elif case == "under-a-file":
        out, word = a_file / "run", "is a file"
    else:  # /proc refuses a new directory, even to root
        out, word = Path(f"/proc/{os.getpid()}/rins-run"), "writ"
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out))
    one_line_error(p, str(out), word)
    assert a_file.read_text() == "x"


@pytest.mark.parametrize("args, word", [
    (["run", "spin-check", "--sim", "--speed", "nan"], "--speed"),
    (["run", "spin-check", "--sim", "--speed", "inf"], "--speed"),
    (["run", "spin-check", "--sim", "--speed", "-2"], "--speed"),
    (["sim", "serve", "imu", "--seconds", "nan"], "--seconds"),
    (["sim", "serve", "imu", "--rate", "inf"], "--rate"),
    (["sim", "serve", "imu", "--speed", "nan"], "--speed"),
    (["sim", "serve", "imu", "--speed", "-1"], "--speed"),
    (["sim", "serve", "table", "--speed", "-1"], "--speed"),
    (["sim", "serve", "table", "--rate", "nan"], "--rate"),
    (["table", "status", "--port", "socket://127.0.0.1:9", "--timeout", "nan"], "--timeout"),
    (["table", "status", "--port", "socket://127.0.0.1:9", "--timeout", "inf"], "--timeout"),
])
def test_non_finite_numeric_options_exit_2(tmp_path, args, word):
    t0 = time.monotonic()
    p = bench(*args, "--out", str(tmp_path / "o")) if args[0] == "run" else bench(*args)
    one_line_error(p, word)
    assert time.monotonic() - t0 < 60  # refused at once, never served or run
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_run_keeps_its_path_file_and_replays_after_the_file_is_gone(tmp_path):
    """A run with procedure.<name>.path_file copies that file into its directory, and
    bench replay runs the copy: deleting (or moving) the original changes nothing."""
    path_file = tmp_path / "turn.toml"
    p = bench("path", "export", "spin-check", "--out", str(path_file))
    assert p.returncode == 0, p.stderr
    text = path_file.read_text().replace("move_by = 90.0", "move_by = 45.0")
    assert text != path_file.read_text()  # a path the built-in settings cannot give
    path_file.write_text(text)
    out = tmp_path / "run"
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out),
              "--set", f"procedure.spin-check.path_file={path_file}")
    assert p.returncode == 0, p.stderr
    assert (out / "path_file.toml").read_text() == text
    path_file.unlink()
    rep = tmp_path / "replay"
    r = bench("replay", str(out), "--out", str(rep))
    assert r.returncode == 0, r.stderr
    before, again = result(out), result(rep)
    assert again["status"] == "completed" and again["duration_s"] == before["duration_s"]
    figures = set(before) - {"procedure", "status", "reason", "backend", "started_at",
                             "duration_s", "imu", "truth", "config"}
    assert figures and {k: again[k] for k in figures} == {k: before[k] for k in figures}
    assert (rep / "path_file.toml").read_text() == text


def test_the_running_result_json_is_written_only_once_raw_exists(tmp_path):
    """A kill -9 at any moment after result.json appears leaves a directory that replays:
    config.toml and raw/ (with meta.json) are there before the running result.json."""
    from bench import settings
    from bench.recorder import Recorder
    from bench.run_record import RunRecord

    out = tmp_path / "run"
    record = RunRecord(out, "spin-check", "sim", settings.load_config(sim=True))
    seen: list[tuple[bool, bool]] = []

    def open_raw() -> Recorder:
        seen.append(((out / "config.toml").is_file(), (out / "result.json").exists()))
        rec = Recorder(out)
        rec.write_meta(procedure="spin-check", protocol="kvh1750", rate_hz=200.0,
                       baudrate=921600, transport="wire")
        return rec

    rec = record.start(open_raw)
    try:
        assert seen == [(True, False)]
        assert (out / "raw" / "meta.json").is_file()
        assert result(out)["status"] == "running"
    finally:
        rec.close()
