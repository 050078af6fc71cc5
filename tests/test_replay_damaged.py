"""``bench replay`` of a recording that is not what its run read: raw/imu.bin missing,
empty, cut short or garbled, meta.json missing or naming another protocol or rate, a
field garbled (``bench export`` and ``bench campaign replay`` refuse the same); ``bench
export`` of a damaged imu.bin or table.log; a run stopped after the path's end; and a
signal while the replay writes its report. In-process (``bench.cli.main``), over one
wire spin-check."""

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


# raw/meta.json: every field the readers use, of its type and range, and as config.toml --

def _meta(run: Path, **fields) -> None:
    meta = json.loads((run / "raw" / "meta.json").read_text())
    (run / "raw" / "meta.json").write_text(json.dumps({**meta, **fields}))


def export(run: Path, out: Path, capsys) -> tuple[int, str]:
    code = main(["export", str(run), "--format", "csv", "--out", str(out)])
    cap = capsys.readouterr()
    return code, (cap.out + cap.err).strip()


def campaign_replay(run: Path, out: Path, capsys) -> tuple[int, str]:
    """Refused before any worker starts: no Dask cluster is opened for these."""
    code = main(["campaign", "replay", str(run), "--out", str(out), "--workers", "1"])
    cap = capsys.readouterr()
    return code, cap.err.strip()


BAD_META = [
    ({"rate_hz": "abc"}, 'rate_hz = "abc": expected a positive finite number'),
    ({"rate_hz": -3}, "rate_hz = -3: expected a positive finite number"),
    ({"rate_hz": 0}, "rate_hz = 0: expected a positive finite number"),
    ({"rate_hz": True}, "rate_hz = True: expected a positive finite number"),
    ({"rate_hz": 1e9}, "rate_hz = 1000000000.0: expected the rate config.toml records "
                       "(200 Hz)"),
    ({"rate_hz": 100}, "rate_hz = 100: expected the rate config.toml records (200 Hz)"),
    ({"transport": "pigeon"}, 'transport = "pigeon": expected "wire" or "direct"'),
    ({"procedure": 3}, "procedure = 3: expected a name"),
    ({"protocol": ["kvh1750"]}, "protocol = ['kvh1750']: expected a name"),
    ({"base_id": -1}, "base_id = -1: expected a CAN id"),
]


@pytest.mark.parametrize("command", [replay, export, campaign_replay])
@pytest.mark.parametrize("fields, expected", BAD_META)
def test_a_garbled_meta_field_is_refused_in_one_line_by_every_reader(
        run, tmp_path, capsys, command, fields, expected):
    _meta(run, **fields)
    code, text = command(run, tmp_path / "out", capsys)
    assert code == 2, text
    assert len(text.splitlines()) == 1, text
    assert text.startswith(f"bench: {run}/raw/meta.json: {expected}"), text
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", [replay, export, campaign_replay])
def test_a_recording_without_meta_json_says_it_is_missing(run, tmp_path, capsys, command):
    (run / "raw" / "meta.json").unlink()
    code, text = command(run, tmp_path / "out", capsys)
    assert code == 2, text
    assert len(text.splitlines()) == 1, text
    assert f"{run}/raw/meta.json: missing; expected" in text and "no protocol" not in text


# bench export of a damaged recording: the checks and the words of bench replay ---------

def _garbage_imu(run: Path) -> None:
    imu = run / "raw" / "imu.bin"
    data = bytearray(imu.read_bytes())
    data[10000:20000] = bytes((i * 37 + 11) % 256 for i in range(10000))
    imu.write_bytes(bytes(data))


def _half_imu(run: Path) -> None:
    imu = run / "raw" / "imu.bin"
    imu.write_bytes(imu.read_bytes()[:40001])


def _zero_imu(run: Path) -> None:
    imu = run / "raw" / "imu.bin"
    imu.write_bytes(bytes(imu.stat().st_size))


@pytest.mark.parametrize("damage, code, words", [
    (_empty_imu, 2, ["raw/imu.bin: empty (result.json counts 2200 samples)"]),
    (_half_imu, 4, ["raw/imu.bin: recording ends at IMU time 5.555 s, before the path's "
                    "end 11 s", "the recording is incomplete", "nothing exported"]),
    (_zero_imu, 4, ["raw/imu.bin: recording ends at IMU time 0.000 s",
                    "the recording is incomplete"]),
    (_garbage_imu, 4, ["raw/imu.bin: damaged: its bytes decode with ", "CRC errors",
                       "where the run counted 0 CRC errors", "nothing exported"]),
])
def test_export_of_a_damaged_imu_recording_says_so_as_replay_does(run, tmp_path, capsys,
                                                                  damage, code, words):
    damage(run)
    got, text = export(run, tmp_path / "exp", capsys)
    assert got == code, text
    assert len(text.splitlines()) == 1 and all(w in text for w in words), text
    assert not (tmp_path / "exp").exists()
    replayed, said = replay(run, tmp_path / "rep", capsys)  # the same verdict
    assert replayed == code and all(w in said for w in words[:2]), said


def _binary_table(run: Path) -> None:
    (run / "raw" / "table.log").write_bytes(bytes(range(256)) * 4)


def _garbled_table(run: Path) -> None:
    log = run / "raw" / "table.log"
    log.write_text(log.read_text().replace("->", "<>").replace("0.000000", "x.y"))


def _cut_table(run: Path) -> None:
    log = run / "raw" / "table.log"
    log.write_bytes(log.read_bytes()[:300])


def _no_table(run: Path) -> None:
    (run / "raw" / "table.log").unlink()


@pytest.mark.parametrize("damage, words", [
    (_binary_table, "raw/table.log: not text (byte 128 is not UTF-8)"),
    (_garbled_table, "raw/table.log: line 1 garbled: 'x.y :interlock:close 1 <> OK'"),
    (_cut_table, "raw/table.log: line 9 garbled (cut short): '0.000000 :mode:position"),
    (_no_table, "raw/table.log: missing"),
])
def test_export_of_an_unreadable_table_log_is_refused_naming_the_line(run, tmp_path,
                                                                      capsys, damage,
                                                                      words):
    damage(run)
    code, text = export(run, tmp_path / "exp", capsys)
    assert code == 2, text
    assert len(text.splitlines()) == 1, text
    assert words in text and "expected the turntable log the recorder writes" in text, text
    assert not (tmp_path / "exp").exists()


def test_export_of_a_killed_run_leaves_out_the_table_line_cut_short(run, tmp_path, capsys):
    _cut_table(run)
    (run / "result.json").write_text(json.dumps({"procedure": "spin-check",
                                                 "status": "running"}))
    code, text = export(run, tmp_path / "exp", capsys)
    assert code == 0, text
    table = (tmp_path / "exp" / "table.csv").read_text().splitlines()
    assert table[0] == "t_s,axis,position_deg,rate_deg_s" and len(table) == 2, table


# a run stopped after the path's end: its recording is complete ---------------------------

@pytest.mark.parametrize("name, phase", [("SIGINT", "running"),
                                         ("SIGTERM", "writing the report")])
def test_a_run_stopped_after_the_paths_end_replays_naming_a_complete_recording(
        run, tmp_path, capsys, name, phase):
    """As a signal 1 s into a warm spin-check leaves it: the whole recording (to 11.5 s,
    the lead past the 11 s path), result.json aborted."""
    res = json.loads((run / "result.json").read_text())
    why = f"stopped by {name} (phase: {phase})"
    (run / "result.json").write_text(json.dumps({**res, "status": "aborted",
                                                 "reason": why}))
    code, text = replay(run, tmp_path / "rep", capsys)
    assert code == 0, text
    again = result(tmp_path / "rep")
    assert again["status"] == "aborted" and again["spin_check"] == res["spin_check"]
    assert again["reason"] == (
        f"{run}/raw/imu.bin: the recording is complete (to IMU time 11.500 s, past the "
        f"path's end 11 s): the run was stopped after the path's end (original: {why})")
