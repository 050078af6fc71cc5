"""``bench replay`` of a recording that is not what its run read: raw/imu.bin missing,
empty, cut short or garbled, meta.json naming another protocol; and a signal while the
replay writes its report. In-process (``bench.cli.main``), over one wire spin-check."""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from pathlib import Path

import pytest
from _runs import wire_spin_check

from bench.cli import main


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    return wire_spin_check(tmp_path_factory, seed=8)


@pytest.fixture
def run(wire_run, tmp_path) -> Path:
    """A copy of the recorded run, to damage."""
    copy = tmp_path / "run"
    shutil.copytree(wire_run[0], copy)
    return copy


def replay(run: Path, out: Path, capsys) -> tuple[int, str]:
    code = main(["replay", str(run), "--out", str(out)])
    cap = capsys.readouterr()
    return code, (cap.out + cap.err).strip()


def result(out: Path) -> dict:
    return json.loads((out / "result.json").read_text())


def _no_imu(run: Path) -> None:
    (run / "raw" / "imu.bin").unlink()


def _empty_imu(run: Path) -> None:
    (run / "raw" / "imu.bin").write_bytes(b"")


def _wrong_protocol(run: Path) -> None:
    meta = json.loads((run / "raw" / "meta.json").read_text())
    (run / "raw" / "meta.json").write_text(json.dumps({**meta, "protocol": "stim300"}))


@pytest.mark.parametrize("damage, names, expected", [
    (_no_imu, "imu.bin: missing", "expected the raw IMU data"),
    (_empty_imu, "imu.bin: empty", "expected the raw IMU data"),
    (_wrong_protocol, "meta.json: protocol 'stim300'", "imu.protocol = 'kvh1750'"),
])
def test_a_recording_without_its_imu_data_is_refused_in_one_line(run, tmp_path, capsys,
                                                                 damage, names, expected):
    damage(run)
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 2, text
    assert len(text.splitlines()) == 1 and names in text and expected in text, text
    assert not (tmp_path / "rep").exists()


def test_a_killed_run_with_no_imu_data_still_replays_aborted(run, tmp_path, capsys):
    """Killed before its IMU streamed: no imu.bin, result.json still ``running``."""
    _no_imu(run)
    (run / "result.json").write_text(json.dumps({"procedure": "spin-check",
                                                 "status": "running"}))
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 0, text
    again = result(tmp_path / "rep")
    assert again["status"] == "aborted" and again["imu"]["samples"] == 0
    assert again["reason"].startswith("the run ended without a result (killed?)")


def test_a_recording_cut_short_fails_naming_where_it_ends(run, tmp_path, capsys):
    imu = run / "raw" / "imu.bin"
    data = imu.read_bytes()
    imu.write_bytes(data[:len(data) // 2])
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 4, text
    again = result(tmp_path / "rep")
    assert again["status"] == "failed" and "None" not in again["reason"]
    assert "raw/imu.bin: recording ends at IMU time 5." in again["reason"]
    assert "before the path's end 11 s" in again["reason"]
    assert "incomplete" in again["reason"] and "None" not in text
    assert (tmp_path / "rep" / "report.md").is_file()


def test_a_garbled_recording_fails_naming_its_health_with_a_result(run, tmp_path, capsys):
    imu = run / "raw" / "imu.bin"
    data = bytearray(imu.read_bytes())
    data[10000:20000] = bytes((i * 37 + 11) % 256 for i in range(10000))
    imu.write_bytes(bytes(data))
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 4, text
    again = result(tmp_path / "rep")
    assert again["status"] == "failed", again
    assert again["reason"].startswith(f"{imu}: damaged: its bytes decode with ")
    assert "CRC errors" in again["reason"] and "resyncs" in again["reason"]
    assert again["imu"]["crc_errors"] > 0 or again["imu"]["lost_samples"] > 0
    assert (tmp_path / "rep" / "report.md").is_file()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_report_is_written_aborts_the_replay(run, tmp_path, capsys,
                                                               monkeypatch, signum):
    """As ``bench run`` does: exit 3, result.json ``aborted`` naming the phase, and
    report.md (the tables)."""
    import bench.run_report

    def signalled(*args, **kwargs):
        os.kill(os.getpid(), signum)
        time.sleep(1.0)  # the handler raises here

    monkeypatch.setattr(bench.run_report, "write_run_report", signalled)
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 3, text
    again = result(tmp_path / "rep")
    name = signal.Signals(signum).name
    assert again["status"] == "aborted", again
    assert again["reason"] == f"stopped by {name} (phase: writing the report)"
    assert (tmp_path / "rep" / "report.md").is_file()
