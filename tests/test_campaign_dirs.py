"""Campaign inputs and directories refused with one line (exit 2) before any cluster starts:
a spec that is not a TOML text file, an ``--out`` that is a file, unrelated or another
spec's campaign, a ``cases.parquet`` that is not a campaign table; and the same spec
resuming its own directory."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.campaign.engine import prepare_dir, rebuild_table, record
from bench.campaign.spec import load_spec, parse_spec
from bench.cli import main

SPEC = 'procedure = "spin-check"\nseeds = { first = 1, count = 2 }\n'
OTHER = SPEC + '[set]\n"sim.scenario" = "realistic"\n'


def _one_line(capsys) -> str:
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err + cap.out
    return err


def _finished_campaign(tmp_path: Path, text: str = SPEC) -> tuple[Path, Path]:
    """A campaign directory whose every case is finished, as `bench campaign run` leaves
    it: running its spec again has nothing to run, so no cluster starts."""
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(text)
    spec = load_spec(spec_path)
    cases = spec.cases()
    out = tmp_path / "camp"
    prepare_dir(spec, cases, out)
    for case in cases:
        record(out, case, {"exit_code": 0, "wall_s": 0.5, "cpu_s": 0.4,
                           "result": {"procedure": "spin-check", "status": "completed",
                                      "spin_check": {"max_abs_difference_deg": 0.01}}})
    rebuild_table(out, cases, list(dict.fromkeys(k for c in cases for k in c.overrides)))
    return spec_path, out


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("kind, words", [
    ("binary", ["a binary file", "expected a TOML text file"]),
    ("latin1", ["not UTF-8 text", "expected a TOML file in UTF-8"]),
    ("directory", ["is a directory", "expected a TOML file"]),
    ("utf16", ["UTF-16 text", "expected a TOML file in UTF-8"]),
    ("bom", ["UTF-8 byte-order mark", "without it"]),
])
def test_a_spec_that_is_not_a_toml_text_file_is_one_line(tmp_path, capsys, kind,
                                                         words) -> None:
    spec = tmp_path / "spec.toml"
    if kind == "binary":
        spec.write_bytes(bytes(range(256)) * 4)
    elif kind == "latin1":
        spec.write_bytes('procedure = "spin-check" # caf\xe9\n'.encode("latin-1"))
    elif kind == "utf16":  # as Windows editors save "Unicode"
        spec.write_bytes('procedure = "spin-check"\n'.encode("utf-16"))
    elif kind == "bom":
        spec.write_bytes('procedure = "spin-check"\n'.encode("utf-8-sig"))
    else:
        spec.mkdir()
    out = tmp_path / "camp"
    assert main(["campaign", "run", str(spec), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert f"campaign spec {spec}" in err and "\\x" not in err  # no raw bytes dumped
    for w in words:
        assert w in err
    assert not out.exists()


def test_a_missing_spec_is_still_named_as_missing(tmp_path, capsys) -> None:
    assert main(["campaign", "run", str(tmp_path / "nope.toml"), "--out",
                 str(tmp_path / "c")]) == 2
    assert f"campaign spec {tmp_path / 'nope.toml'} does not exist" in _one_line(capsys)


def _recorded_run(tmp_path: Path) -> Path:
    """Enough of a wire run for `campaign replay` to accept it as a recording."""
    run = tmp_path / "run"
    (run / "raw").mkdir(parents=True)
    (run / "raw" / "imu.bin").write_bytes(b"\x00" * 64)
    (run / "config.toml").write_text("")
    (run / "result.json").write_text(json.dumps({"procedure": "spin-check",
                                                 "status": "completed"}))
    return run


@pytest.mark.parametrize("command", ["run", "replay"])
def test_an_out_that_is_a_file_is_refused(tmp_path, capsys, command) -> None:
    target = tmp_path / "afile"
    target.write_text("keep me\n")
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    what = str(spec) if command == "run" else str(_recorded_run(tmp_path))
    assert main(["campaign", command, what, "--out", str(target)]) == 2
    err = _one_line(capsys)
    assert f"--out {target}: is a file" in err
    assert target.read_text() == "keep me\n"


@pytest.mark.parametrize("command", ["run", "replay"])
def test_an_unrelated_non_empty_out_is_not_written_into(tmp_path, capsys,
                                                        command) -> None:
    target = tmp_path / "mine"
    target.mkdir()
    (target / "important.txt").write_text("x")
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    what = str(spec) if command == "run" else str(_recorded_run(tmp_path))
    assert main(["campaign", command, what, "--out", str(target)]) == 2
    err = _one_line(capsys)
    assert f"--out {target}" in err and "not empty" in err
    assert sorted(p.name for p in target.iterdir()) == ["important.txt"]


def test_a_previous_replay_directory_is_not_replayed_into(tmp_path, capsys) -> None:
    target = tmp_path / "replayed"
    (target / "run").mkdir(parents=True)
    (target / "changes.md").write_text("# Replay\n")
    assert main(["campaign", "replay", str(_recorded_run(tmp_path)), "--out",
                 str(target)]) == 2
    assert "not empty" in _one_line(capsys)


def test_the_same_spec_resumes_its_own_directory(tmp_path, capsys) -> None:
    spec_path, out = _finished_campaign(tmp_path)
    before = _snapshot(out / "cases")
    # the same spec in another file, with a comment and another worker_memory_mb
    again = tmp_path / "again.toml"
    again.write_text("# resumed\nworker_memory_mb = 512\n" + SPEC)
    for path in (spec_path, again):
        assert main(["campaign", "run", str(path), "--out", str(out)]) == 0
        cap = capsys.readouterr()
        assert "2 of 2 cases already finished" in cap.err
        assert "(0 run now)" in cap.out
    assert _snapshot(out / "cases") == before
    assert json.loads((out / "campaign.json").read_text())["spec"]["set"] == \
        {"sim.transport": "direct"}


@pytest.mark.parametrize("text, words", [
    (OTHER, ['[set] "sim.scenario"', '"realistic" in', "absent in"]),
    (SPEC.replace("count = 2", "count = 3"), ["seeds.count: 3 in", "2 in"]),
    (SPEC + '[set]\n"sim.transport" = "wire"\n', ['[set] "sim.transport"', '"wire"']),
    (SPEC + "keep_raw = true\n", ["keep_raw: true in", "false in"]),
    (SPEC.replace("spin-check", "self-calibration"), ["procedure:"]),
])
def test_another_spec_into_a_campaign_directory_is_refused(tmp_path, capsys, text,
                                                           words) -> None:
    _, out = _finished_campaign(tmp_path)
    before = _snapshot(out)
    other = tmp_path / "other.toml"
    other.write_text(text)
    assert main(["campaign", "run", str(other), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert f"--out {out} is the campaign directory of another spec" in err
    assert str(other) in err and str(out / "campaign.json") in err
    for w in words:
        assert w in err
    assert _snapshot(out) == before  # not its campaign.toml either


def test_a_directory_from_before_campaign_json_is_checked_by_its_cases(tmp_path,
                                                                       capsys) -> None:
    # the old layout (campaign.toml, cases/, no campaign.json), after the old code let a
    # second spec overwrite campaign.toml: the cases there still ran with the first one's
    _, out = _finished_campaign(tmp_path)
    (out / "campaign.json").unlink()
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    (out / "campaign.toml").write_text(OTHER)
    assert main(["campaign", "run", str(other), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert "case seed-0001 there ran with seed 1" in err and "sim.scenario" in err
    assert not (out / "campaign.json").exists()
    # and one whose campaign.toml is its cases' spec resumes, and gets its campaign.json
    (out / "campaign.toml").write_text(SPEC)
    spec = tmp_path / "spec.toml"
    assert main(["campaign", "run", str(spec), "--out", str(out)]) == 0
    assert "2 of 2 cases already finished" in capsys.readouterr().err
    assert json.loads((out / "campaign.json").read_text())["spec"] == \
        load_spec(spec).identity()


def test_a_garbled_campaign_json_is_one_line(tmp_path, capsys) -> None:
    spec, out = _finished_campaign(tmp_path)
    (out / "campaign.json").write_text("{not json")
    assert main(["campaign", "run", str(spec), "--out", str(out)]) == 2
    assert f"{out / 'campaign.json'} is not the record" in _one_line(capsys)


def test_the_identity_holds_set_and_grid_not_the_worker_memory() -> None:
    base = {"procedure": "spin-check", "seeds": {"first": 1, "count": 2}}
    a = parse_spec(base).identity()
    assert parse_spec({**base, "worker_memory_mb": 64}).identity() == a
    assert parse_spec({**base, "set": {"sim.transport": "direct"}}).identity() == a
    assert parse_spec({**base, "set": {"sim.scenario": "lab"}}).identity() != a
    assert parse_spec({**base, "grid": {"site.latitude_deg": [0.0]}}).identity() != a
    assert parse_spec({**base, "seeds": {"first": 1, "count": 2,
                                         "distinct": True}}).identity() != a


@pytest.mark.parametrize("content, words", [
    (b"garbage, not parquet\n", ["not a readable Parquet file", "magic bytes"]),
    (b"", ["not a readable Parquet file"]),
    (None, ["without the campaign's case columns", "case_id, seed, status"]),
])
def test_a_cases_parquet_that_is_not_a_campaign_table_is_one_line(tmp_path, capsys,
                                                                  content, words) -> None:
    path = tmp_path / "cases.parquet"
    if content is None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({"x": [1, 2]}), path)
    else:
        path.write_bytes(content)
    assert main(["campaign", "report", str(tmp_path)]) == 2
    err = _one_line(capsys)
    assert f"{path}:" in err and "expected the Parquet table `bench campaign run` writes" \
        in err
    for w in words:
        assert w in err
    assert not (tmp_path / "report.md").exists()
    # as the nominal campaign of another report, too
    (tmp_path / "g").mkdir()
    _, good = _finished_campaign(tmp_path / "g")  # a real table to report on
    assert main(["campaign", "report", str(good), "--nominal", str(tmp_path)]) == 2
    assert f"{path}:" in _one_line(capsys)
