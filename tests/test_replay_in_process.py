"""``bench replay`` and one ``bench campaign replay`` task in-process (no Dask): a run
recorded through the wire processed again from its raw bytes gives its figures bit for
bit, and what is not a recording is refused before anything runs."""

from __future__ import annotations

import json

import pytest
from _runs import wire_spin_check

from bench.campaign.replay import figure_changes, recorded_runs, replay_task
from bench.errors import ConfigError


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    return wire_spin_check(tmp_path_factory, seed=6)


def test_a_replay_task_gives_the_recorded_figures_bit_for_bit(wire_run, tmp_path):
    run, res = wire_run
    assert recorded_runs([run]) == [("spin", run)]
    out = replay_task(str(run), str(tmp_path / "again"))
    assert out["exit_code"] == 0, out["result"]
    again = out["result"]
    assert again["spin_check"] == res["spin_check"]
    assert json.loads((tmp_path / "again" / "result.json").read_text()) == again
    changes = figure_changes(res, again)
    assert any(c["figure"] == "spin_check.max_abs_difference_deg" for c in changes)
    assert not [c for c in changes if c["changed"] and c["figure"].startswith("spin_check")]


def test_what_is_not_a_recording_is_refused_naming_it(wire_run, tmp_path):
    run, _ = wire_run
    with pytest.raises(ConfigError, match="expected its result.json"):
        recorded_runs([tmp_path])
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "result.json").write_text((run / "result.json").read_text())
    with pytest.raises(ConfigError, match="expected config.toml and raw/"):
        recorded_runs([bare])
    # a failing replay comes back as a value: exit 2, why in the reason
    out = replay_task(str(bare), str(tmp_path / "out"))
    assert out["exit_code"] == 2 and out["result"]["status"] == "failed"
